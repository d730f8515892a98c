"""A generic FMI 2.0 co-simulation engine: SSP systems (``ssp``), FMU units (``unit``), the
master (``master``, its C loop ``kernel``), archive checks (``archive``), container FMUs
(``container``) and batches (``batch``: one run in ``runs``, where it runs in ``executors``:
this process, local worker processes or dask). It names no plant: the
paper's study is the ``study`` package on top of it."""
