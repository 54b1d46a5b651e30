"""Compiled artifacts: C generation, compilation, the hash-keyed cache under generated/."""
