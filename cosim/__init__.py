"""A generic FMI 2.0 co-simulation engine: SSP systems (``ssp``), FMU units (``unit``), the
master (``master``, its C loop ``kernel``), archive checks (``archive``), container FMUs
(``container``) and batches on local processes or dask (``batch``). It names no plant: the
paper's study is the ``study`` package on top of it."""
