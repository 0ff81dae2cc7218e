"""Many files or a sweep at once: serial, local processes or a Dask cluster."""
