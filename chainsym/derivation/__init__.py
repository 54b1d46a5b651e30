"""Symbolic derivation (SymPy) of every ingredient of the distributed tracking laws."""
