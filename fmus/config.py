"""Build-time configuration of units whose size depends on the system (PreFilter, Reference).

The build writes ``unit_config.json`` into the FMU's resources; the unit reads it when it is
instantiated, so the dimensions are fixed at build time and the values are start values.
"""

from __future__ import annotations

import json
from pathlib import Path

CONFIG_NAME = "unit_config.json"


def read_config(resources: str | None) -> dict:
    if resources is None:
        raise FileNotFoundError("this unit needs its resources folder (unit_config.json)")
    return json.loads((Path(resources) / CONFIG_NAME).read_text())
