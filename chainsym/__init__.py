"""chainsym: distributed tracking controllers for fleets of nonholonomic robots.

Pipeline: spec (YAML) -> symbolic derivation (SymPy) -> emitted CasADi functions ->
compiled C -> fixed-step multi-agent integrator -> results, plots, LaTeX.
"""

__version__ = "0.1.0"
