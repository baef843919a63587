"""Stage 7: the C export of the controller and its host runtime."""
