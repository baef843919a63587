"""Stages 1-4: the plant description, the symbolic derivation, its proofs and the one road to CasADi."""
