"""Build-time configuration of units whose size depends on the system (PreFilter, Reference),
and of the plants and feedbacks built for a machine file's machine.

The build writes ``unit_config.json`` into the FMU's resources; the unit reads it when it is
instantiated, so the dimensions are fixed at build time and the values are start values. A plant
or feedback of the paper's machine has none (``machine_values`` is then empty).
"""

from __future__ import annotations

import json
from pathlib import Path

CONFIG_NAME = "unit_config.json"


def read_config(resources: str | None) -> dict:
    if resources is None:
        raise FileNotFoundError("this unit needs its resources folder (unit_config.json)")
    return json.loads((Path(resources) / CONFIG_NAME).read_text())


def machine_values(resources: str | None) -> dict:
    """A plant's or feedback's build-time values: ``parameters`` (the physical parameters' start
    values, a machine file's nominal p0), ``y0`` (the tracked outputs where the plant starts at
    rest) and ``machine`` (the file's path and SHA-256); {} for the paper's machine."""
    if resources is None or not (Path(resources) / CONFIG_NAME).is_file():
        return {}
    return read_config(resources)
