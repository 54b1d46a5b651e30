"""Sweeps and Monte Carlo runs of one spec on Dask workers (``chainsym sweep``).

    grid      --set PATH=V1,V2,... and --seeds parsed, the product of them, every
              combination validated as a Spec before anything runs
    ship      the artifact packed as bytes on the client and installed into a worker's own
              cache root (under chainsym's lock, verified like a cache entry)
    store     runs.csv appended one row at a time (flush + fsync), resumed by run id;
              runs.parquet where pyarrow is installed; sweep.json
    execute   the runs as Dask tasks (retried when a worker dies) and the returned table
    plots     heatmap (two varying paths), error distributions over seeds, failure list
"""

from .execute import sweep
from .store import as_columns

__all__ = ["sweep", "as_columns"]
