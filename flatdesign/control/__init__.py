"""Stage 5: the two-loop controller (inner loop from the derivation, linear outer loop, certification)."""
