"""Child process of tests/test_locale.py: the units' error paths, FMU states and a closed loop
under the C library locale ``argv[1]`` ("-": leave it; Python itself keeps LC_NUMERIC at "C" for
C code, so the child sets it through libc as a Qt or desktop host would), one JSON line out.
Native units also take two Model Exchange error paths through the ME container of their system
(cosim/me_container.py).

Run as ``python tests/locale_child.py LOCALE FMU_DIR SSP``.
"""

import ctypes
import hashlib
import json
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from varload.cosim.master import Master  # noqa: E402
from varload.cosim.unit import Unit, UnitError  # noqa: E402

LC_ALL = 6  # glibc


def c_locale(name: str) -> str:
    """Switch the C library's locale; return how its printf writes 0.5 (proof it took effect)."""
    libc = ctypes.CDLL(None)
    libc.setlocale.restype = ctypes.c_char_p
    libc.setlocale.argtypes = [ctypes.c_int, ctypes.c_char_p]
    if name != "-" and libc.setlocale(LC_ALL, name.encode()) is None:
        raise SystemExit(f"setlocale({name}) failed")
    buf = ctypes.create_string_buffer(16)
    libc.snprintf(buf, 16, b"%.1f", ctypes.c_double(0.5))
    return buf.value.decode()


def error_of(fmu: Path, calls) -> dict:
    """What ``calls(unit)`` raises, and the serialised state after it (the latched error in it)."""
    with Unit(fmu, "u") as u:
        try:
            calls(u)
            message = None
        except UnitError as err:
            message = str(err)
        state = u.get_state()
        digest = hashlib.sha256(u.serialize(state)).hexdigest()
        u.free_state(state)
    return {"message": message, "state": digest}


def nan_input(u):
    u.initialize()
    u.step(0.0, 1e-2)
    u.set({"tau[1]": float("nan")})


def bad_h(u):
    u.initialize()
    u.step(0.0, 1e-2)
    u.step(1e-2, -0.25)


def me_errors(ssp_dir: Path) -> dict:
    """A NaN continuous state given at t = 0.25 s, and a slack rope that fmpy's ME loop (CVode's
    root finding) runs into: the messages the host's logger gets from the containers."""
    from fmpy import simulate_fmu
    from me_host import MeUnit

    from varload.cosim.me_container import build_me_container

    out = {}
    with tempfile.TemporaryDirectory(prefix="varload_locale_me_") as tmp:
        work = Path(tmp)
        unit = MeUnit(build_me_container(ssp_dir / "scara_prefilter.ssp", work), work / "loop")
        unit.initialize()
        unit.continuous()
        unit.fmu.setTime(0.25)
        x = unit.get_states()
        x[unit.states.index("plant.x[2]")] = float("nan")
        try:
            unit.set_states(x)
        except Exception as err:  # fmpy's FMICallException
            out["nan_state"] = {"call": str(err), "messages": unit.messages}
        unit.free()
        logged = []
        try:
            simulate_fmu(
                str(build_me_container(ssp_dir / "crane_nominal.ssp", work)),
                fmi_type="ModelExchange",
                relative_tolerance=1e-8,
                stop_time=2.0,
                logger=lambda *a: logged.append(a[-1].decode()),
                start_values={"reference.amplitude[2]": 0.3, "reference.omega[2]": 7.0, "reference.phase[2]": 0.0},
            )
        except Exception as err:
            out["slack_rope"] = {"call": str(err), "messages": logged}
    return out


def main(locale: str, fmu_dir: Path, ssp: Path) -> dict:
    out = {"printf": c_locale(locale)}
    plant = fmu_dir / "ScaraPlant.fmu"
    out["bad_h"] = error_of(plant, bad_h)
    out["nan_input"] = error_of(plant, nan_input)
    out["bad_parameter"] = error_of(plant, lambda u: u.initialize({"m4": -1.0}))
    out["healthy"] = error_of(plant, lambda u: (u.initialize({"m4": 2.5}), u.step(0.0, 0.015)))
    with Master(ssp) as m:
        result = m.run(stop_time=0.3, step_size=1e-3)
    out["loop"] = hashlib.sha256(result.tobytes()).hexdigest()
    out["loop_end"] = [repr(float(result[name][-1])) for name in result.dtype.names]
    if b"<ModelExchange" in zipfile.ZipFile(plant).read("modelDescription.xml"):  # the native units
        out["me"] = me_errors(ssp.parent)
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3]))), flush=True)
