"""FMI 2.0 co-simulation units (pythonfmu) wrapping ``plants`` and ``controllers``: one slave
module per unit (``varload_*.py``), their base class (``base.py``), the build (``build.py``) and
the C status shim (``shim/``)."""
