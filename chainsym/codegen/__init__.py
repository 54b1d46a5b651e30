"""Emission: SymPy expressions -> CasADi SX functions (per agent, graph-independent)."""
