"""fmu-manipulation-toolbox's static checks (`fmutool -check`) pass on every FMU we build;
a copy with one start value removed fails them, so the check can fail."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from .conftest import require_host

pytestmark = pytest.mark.slow  # fmutool -check on every FMU

MODELS = [
    "ScaraPlant",
    "ScaraFeedback",
    "CranePlant",
    "CraneFeedback",
    "ScaraReference",
    "CraneReference",
    "ScaraPreFilter",
    "CranePreFilter",
]


def fmutool(fmu: Path) -> subprocess.CompletedProcess:
    require_host("fmutool", "fmu_manipulation_toolbox")
    exe = Path(sys.executable).parent / "fmutool"
    return subprocess.run([str(exe), "-input", str(fmu), "-check"], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("model", MODELS)
def test_fmutool_check_passes(any_fmu_dir, model):
    done = fmutool(any_fmu_dir / f"{model}.fmu")
    out = done.stdout + done.stderr
    assert done.returncode == 0, out
    assert "compliant with FMI-2.0" in out and "No semantic error" in out


def test_fmutool_check_catches_a_missing_start_value(fmu_dir, tmp_path):
    broken = tmp_path / "ScaraPlant.fmu"
    with zipfile.ZipFile(fmu_dir / "ScaraPlant.fmu") as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'<Real start="15" unit="kg"', b'<Real unit="kg"', 1)  # m1
            dst.writestr(item, data)
    done = fmutool(broken)
    assert done.returncode != 0 and "'m1': a start value is required" in done.stdout + done.stderr
