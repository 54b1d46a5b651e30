"""Outputs of a run: the summary record, the results folder, PNG plots, ``chainsym show``
rendering and the LaTeX report (import the module you need: ``show`` does not load
matplotlib)."""
