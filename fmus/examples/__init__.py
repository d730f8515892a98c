"""Small FMUs for examples and tests, built on demand (none is shipped): units that varload did
not generate, as a user's own FMUs are.

``oscillator_fmu(folder)``: ``Oscillator.fmu``, an undamped mass on a spring (parameters k, m,
x0; input F; outputs x, v) stepped in closed form, so its result is the analytic one.
"""

from __future__ import annotations

import sys
from pathlib import Path


def oscillator_fmu(folder) -> Path:
    """Build ``folder/Oscillator.fmu`` (pythonfmu, FMI 2.0 co-simulation) and return its path.

    Examples
    --------
    >>> import tempfile
    >>> oscillator_fmu(tempfile.mkdtemp()).name
    'Oscillator.fmu'
    """
    from pythonfmu import FmuBuilder

    script = Path(__file__).with_name("oscillator.py")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    try:
        return Path(FmuBuilder.build_FMU(script, dest=folder / "Oscillator.fmu"))
    finally:  # the builder leaves the script's folder on sys.path
        sys.path[:] = [p for p in sys.path if p != str(script.parent)]
