"""Locale: a unit gives the same messages, results and FMU states under a comma-decimal
LC_NUMERIC (de_DE.UTF-8, what a German desktop host gets from setlocale(LC_ALL, "")) as under
"C" -- the native runtime formats its numbers by exact integer arithmetic, never with printf or
strtod (before: its repr loop never round-tripped, read past a buffer and hung fmi2DoStep).
Each run is a child process (tests/locale_child.py) that sets the C library's locale itself."""

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


def child(locale: str, fmu_dir: Path, ssp: Path) -> dict:
    done = subprocess.run(
        [sys.executable, str(HERE / "locale_child.py"), locale, str(fmu_dir), str(ssp)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, f"locale {locale}: exit {done.returncode}\n{done.stderr[-3000:]}"
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("kind", ["python", "native"])
def test_comma_decimal_locale_gives_the_same_messages_results_and_states(kind, request, comma_locale):
    fmu_dir = request.getfixturevalue("fmu_dir" if kind == "python" else "native_dir")
    ssp = request.getfixturevalue("ssp_dir" if kind == "python" else "native_ssp_dir") / "scara_prefilter.ssp"
    with ThreadPoolExecutor(max_workers=2) as pool:
        plain, german = pool.map(lambda loc: child(loc, fmu_dir, ssp), ["-", comma_locale])
    assert (plain["printf"], german["printf"]) == ("0.5", "0,5")  # the child's C library did switch
    plain.pop("printf"), german.pop("printf")
    assert german == plain
    # the messages format non-integer doubles (t, h, the input): Python's repr, in either locale
    assert "communication step size -0.25 at t = 0.01 s must be > 0" in german["bad_h"]["message"]
    assert "input tau[1] = nan at t = 0.01 s is not finite" in german["nan_input"]["message"]
    assert "parameter m4 = -1.0" in german["bad_parameter"]["message"]
    assert german["healthy"]["message"] is None
    if kind == "native":  # Model Exchange through the container (cosim/me_container.py)
        nan = german["me"]["nan_state"]
        assert "fmi2SetContinuousStates" in nan["call"]
        assert "plant: continuous state x[2] = nan at t = 0.25 s is not finite" in nan["messages"]
        assert "unit plant (ScaraPlant): fmi2SetContinuousStates returned fmi2Error" in nan["messages"]
        slack = next(m for m in german["me"]["slack_rope"]["messages"] if "slack rope" in m)
        assert slack.startswith("plant: at t = 0.48") and "tension T_L = 0.0 N must stay > 0" in slack, slack
