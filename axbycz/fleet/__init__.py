"""Many independent tasks at once: ``executors`` runs them on one machine's processes or on a
Dask cluster, results in input order; ``batch_runs`` calibrates one data set per cell of a fleet
and writes one summary."""
