"""Build every unit as an FMI 2.0 co-simulation FMU with pythonfmu (``varload build``).

Each FMU's resources hold its slave module, the ``plants``, ``controllers`` and ``fmus``
packages it wraps (the same code the monolithic loop runs), a ``requirements.txt`` for the
importing machine and, for the sized units, ``unit_config.json``.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy
from pythonfmu import FmuBuilder

import controllers
import plants
from controllers.closed_loop import SCARA_STEP
from controllers.reference import crane_sinusoid

HERE = Path(__file__).resolve().parent
PACKAGES = [Path(plants.__file__).parent, Path(controllers.__file__).parent, HERE]

CHANNEL_UNITS = {"scara": ["rad", "rad", "m", "rad"], "crane": ["m", "m"]}


@dataclass(frozen=True)
class UnitSpec:
    """One FMU to build: its slave module, file name and (for sized units) its configuration."""

    model_name: str
    script: str
    config: dict | None = field(default=None)


def reference_configs() -> list[UnitSpec]:
    sine = crane_sinusoid()
    return [
        UnitSpec("ScaraReference", "varload_reference.py", {
            "model_name": "ScaraReference", "system": "SCARA", "order": 2, "kind": 0,
            "amplitude": list(SCARA_STEP), "t_step": 1.0, "omega_m": 2.0, "xi_m": 0.8,
            "units": CHANNEL_UNITS["scara"]}),
        UnitSpec("CraneReference", "varload_reference.py", {
            "model_name": "CraneReference", "system": "crane", "order": 4, "kind": 2,
            "amplitude": sine.amplitude.tolist(), "offset": sine.offset.tolist(),
            "omega": sine.omega.tolist(), "phase": sine.phase.tolist(), "t_step": 0.0,
            "omega_m": 0.5, "xi_m": 0.8, "units": CHANNEL_UNITS["crane"]}),
    ]


def prefilter_spec(design: dict) -> UnitSpec:
    """The PreFilter unit of a design file (``{"system": ..., "K": {"A", "B", "C", "D"}}``)."""
    system = design["system"]
    if system not in CHANNEL_UNITS:
        raise ValueError(f"design system {system!r}: expected one of {sorted(CHANNEL_UNITS)}")
    K = design["K"]
    name = f"{system.capitalize()}PreFilter"
    cfg = {"model_name": name, "system": system, "units": CHANNEL_UNITS[system],
           "additive": bool(design.get("additive", False))}
    for key in "ABCD":
        cfg[key] = np.asarray(K[key], dtype=float).tolist()
    return UnitSpec(name, "varload_prefilter.py", cfg)


FIXED_UNITS = [UnitSpec("ScaraPlant", "varload_scara_plant.py"),
               UnitSpec("ScaraFeedback", "varload_scara_feedback.py"),
               UnitSpec("CranePlant", "varload_crane_plant.py"),
               UnitSpec("CraneFeedback", "varload_crane_feedback.py")]


def build_unit(spec: UnitSpec, out_dir: Path) -> Path:
    """Write ``out_dir/<model_name>.fmu`` and return its path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="varload_build_") as tmp:
        extra = []
        req = Path(tmp) / "requirements.txt"
        req.write_text(f"numpy>={np.__version__}\nscipy>={scipy.__version__}\n")
        extra.append(req)
        if spec.config is not None:
            cfg = Path(tmp) / "unit_config.json"
            cfg.write_text(json.dumps(spec.config, indent=1))
            extra.append(cfg)
        return Path(FmuBuilder.build_FMU(HERE / spec.script, dest=out_dir / f"{spec.model_name}.fmu",
                                         project_files=[*PACKAGES, *extra]))


def build_all(out_dir: Path, designs: list[Path] = ()) -> list[Path]:
    """Build the fixed units, both references and one PreFilter per design file."""
    specs = FIXED_UNITS + reference_configs()
    for path in designs:
        specs.append(prefilter_spec(json.loads(Path(path).read_text())))
    return [build_unit(s, out_dir) for s in specs]
