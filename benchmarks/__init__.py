"""chainsym's performance benchmark (``benchmarks/run.py``; see benchmarks/README.md).

Modules import nothing heavy at import time: the measurement children of ``run.py --child``
load only what they measure."""
