"""FMI 2.0 co-simulation units (pythonfmu) wrapping ``plants`` and ``controllers``.

Empty so far: the units are issue 3. Nothing here is imported by the rest of the package yet.
"""
