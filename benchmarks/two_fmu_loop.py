"""A master's own cost per macro step (the two-FMU loop): two C FMUs
that cost next to nothing (benchmarks/two_fmu/loop_fmu.c: a damped mass and a PD law in
feedback), the same SSP in our master (Gauss-Seidel: the C loop; Jacobi: the Python loop),
OSP libcosim, ecos (ecospy, in process) and fmpy's simulate_ssp, at h = 2^-10 s (~1 ms, exact
under repeated addition, so every host sees the same time points).

Before timing, each host's answer is checked against the closed form of the sampled-data loop
(Jacobi or Gauss-Seidel, see ``exact``).

    python benchmarks/two_fmu_loop.py [--steps 20000] [--out benchmarks/results/two_fmu_loop.json]
"""

import argparse
import json
import shutil
import subprocess
import tempfile
import time
import uuid
import zipfile
from pathlib import Path

import numpy as np
from scipy.linalg import expm

from varload.cosim.master import Master
from varload.cosim.ssp import pack
from varload.study.systems import SystemSpec

HERE = Path(__file__).resolve().parent
H = 2.0**-10
M, C, X0, KP, KD = 1.0, 0.5, 1.0, 4.0, 1.0
MODELS = {
    "Mass": (
        "MASS",
        [
            ("x", "output", None, 0, "m"),
            ("v", "output", None, 1, "m/s"),
            ("F", "input", 0.0, 2, "N"),
            ("m", "parameter", M, 3, "kg"),
            ("c", "parameter", C, 4, "N.s/m"),
            ("x0", "parameter", X0, 5, "m"),
        ],
    ),
    "PD": (
        "PD",
        [
            ("F", "output", None, 0, "N"),
            ("x", "input", X0, 1, "m"),
            ("v", "input", 0.0, 2, "m/s"),
            ("kp", "parameter", KP, 3, "N/m"),
            ("kd", "parameter", KD, 4, "N.s/m"),
        ],
    ),
}
SPEC = SystemSpec(
    "two_fmu_loop",
    "damped mass with a PD law (C FMUs, benchmark only)",
    {"mass": "Mass", "pd": "PD"},
    (("mass", "x", "pd", "x"), ("mass", "v", "pd", "v"), ("pd", "F", "mass", "F")),
    {},
    stop_time=10.0,
)


def model_description(model: str, variables) -> str:
    rows, outputs = [], []
    for i, (name, causality, start, vr, _unit) in enumerate(variables, 1):
        var = "fixed" if causality == "parameter" else "continuous"
        init = "" if causality == "input" else (' initial="exact"' if causality == "parameter" else "")
        start_attr = f' start="{start!r}"' if start is not None else ""
        rows.append(
            f'  <ScalarVariable name="{name}" valueReference="{vr}" causality="{causality}" '
            f'variability="{var}"{init}><Real{start_attr}/></ScalarVariable>'
        )
        if causality == "output":
            outputs.append((i, name))
    deps = {"F": "x v"}  # the PD output reads both inputs
    index = {name: i for i, (name, *_rest) in enumerate(variables, 1)}
    unknowns = (
        "".join(
            f'<Unknown index="{i}" dependencies="{" ".join(str(index[d]) for d in deps.get(name, "").split())}"/>'
            for i, name in outputs
        )
        if model == "PD"
        else "".join(f'<Unknown index="{i}" dependencies=""/>' for i, _ in outputs)
    )
    return (
        f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" modelName="{model}" '
        f'guid="{{{uuid.uuid5(uuid.NAMESPACE_URL, "varload-bench-" + model)}}}" '
        f'variableNamingConvention="structured">\n'
        f'<CoSimulation modelIdentifier="{model}" canHandleVariableCommunicationStepSize="true"/>\n'
        f'<DefaultExperiment startTime="0" stopTime="10" stepSize="{H!r}"/>\n<ModelVariables>\n'
        + "\n".join(rows)
        + f"\n</ModelVariables>\n<ModelStructure><Outputs>{unknowns}</Outputs>"
        f"<InitialUnknowns>{unknowns}</InitialUnknowns></ModelStructure>\n</fmiModelDescription>\n"
    )


def build(folder: Path) -> Path:
    """Compile both FMUs and pack the SSP into ``folder``; returns the .ssp."""
    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    headers = Path(fmpy.__file__).parent / "c-code"
    for model, (flag, variables) in MODELS.items():
        so = folder / f"{model}.so"
        subprocess.run(
            [
                cc,
                "-shared",
                "-fPIC",
                "-O2",
                f"-D{flag}",
                f"-I{headers}",
                "-o",
                str(so),
                str(HERE / "two_fmu" / "loop_fmu.c"),
                "-lm",
            ],
            check=True,
        )
        with zipfile.ZipFile(folder / f"{model}.fmu", "w") as z:
            z.writestr("modelDescription.xml", model_description(model, variables))
            z.write(so, f"binaries/linux64/{model}.so")
    return pack(SPEC, folder, folder, sources=None)


def exact(n: int, order: str) -> np.ndarray:
    """x at the n + 1 communication points of the sampled-data loop, in closed form.
    Gauss-Seidel: F_k = -kp x_k - kd v_k held over [t_k, t_k+1]; Jacobi: F_k from x_k-1, v_k-1."""
    A = np.array([[0.0, 1.0], [0.0, -C / M]])
    B = np.array([[0.0], [1.0 / M]])
    E = expm(np.block([[A, B], [np.zeros((1, 3))]]) * H)
    Phi, Gam = E[:2, :2], E[:2, 2:]
    K = np.array([[-KP, -KD]])
    s, prev, xs = np.array([[X0], [0.0]]), np.array([[X0], [0.0]]), []
    for _ in range(n + 1):
        xs.append(s[0, 0])
        u = K @ (s if order == "gauss-seidel" else prev)
        prev, s = s, Phi @ s + Gam @ u
    return np.array(xs)


def ours(ssp, steps, order):
    with Master(ssp, record=["mass.x"]) as m:
        t0 = time.perf_counter()
        res = m.run(steps * H, H, order=order)
        return time.perf_counter() - t0, res["mass.x"]


def libcosim(ssp, steps):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=int(round(H * 1e9)))
    idx = ex.slave_index_from_instance_name("mass")
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    t0 = time.perf_counter()
    ex.simulate_until(int(round(steps * H * 1e9)))
    wall = time.perf_counter() - t0
    return wall, obs.last_real_values(idx, [0])[0]


def ecos(ssp, steps):
    from ecospy import EcosLib, EcosSimulation

    EcosLib.set_log_level("err")
    with EcosSimulation(ssp_path=str(ssp), step_size=H) as sim:
        sim.init()
        t0 = time.perf_counter()
        sim.step(steps)
        wall = time.perf_counter() - t0
        x = sim.get_real("mass::x")
        sim.terminate()
    return wall, x


def fmpy_ssp(ssp, steps):
    from fmpy.ssp.simulation import simulate_ssp

    t0 = time.perf_counter()
    res = simulate_ssp(str(ssp), stop_time=steps * H, step_size=H)
    return time.perf_counter() - t0, res


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--out", default="benchmarks/results/two_fmu_loop.json")
    args = ap.parse_args()
    n = args.steps
    rows = {}
    with tempfile.TemporaryDirectory(prefix="varload_2fmu_") as tmp:
        ssp = build(Path(tmp))
        gs, jac = exact(n, "gauss-seidel"), exact(n, "jacobi")
        for order in ("gauss-seidel", "jacobi"):
            wall, x = ours(ssp, n, order)
            err = float(np.abs(x - (gs if order == "gauss-seidel" else jac)).max())
            rows[f"varload master ({order})"] = {"us_per_step": 1e6 * wall / n, "error_vs_exact": err}
        wall, x = libcosim(ssp, n)
        rows["libcosim"] = {"us_per_step": 1e6 * wall / n, "error_vs_exact": abs(x - jac[-1])}
        try:
            wall, x = ecos(ssp, n)
            rows["ecos (in process)"] = {"us_per_step": 1e6 * wall / n, "error_vs_exact": abs(x - jac[-1])}
        except Exception as err:  # noqa: BLE001 -- reported
            rows["ecos (in process)"] = {"failed": str(err)[:200]}
        try:
            wall, res = fmpy_ssp(ssp, n)
            x = res["mass.x"] if "mass.x" in res.dtype.names else res[res.dtype.names[1]]
            rows["fmpy simulate_ssp"] = {
                "us_per_step": 1e6 * wall / n,
                "error_vs_exact": float(min(abs(x[-1] - gs[-1]), abs(x[-1] - jac[-1]))),
            }
        except Exception as err:  # noqa: BLE001 -- reported
            rows["fmpy simulate_ssp"] = {"failed": f"{type(err).__name__}: {str(err)[:200]}"}
    print(f"two C FMUs in a loop, {n} steps of h = 2^-10 s; error: |x - closed form| (final, or max for ours)")
    print(f"{'host':32s} {'us/step':>8s} {'error':>9s}")
    for host, r in rows.items():
        if "failed" in r:
            print(f"{host:32s}  failed: {r['failed']}")
        else:
            print(f"{host:32s} {r['us_per_step']:8.1f} {r['error_vs_exact']:9.1e}")
    best_ecos = min(
        (r["us_per_step"] for k, r in rows.items() if k.startswith("ecos") and "us_per_step" in r), default=None
    )
    if best_ecos:
        ratio = rows["varload master (gauss-seidel)"]["us_per_step"] / best_ecos
        print(f"varload master / ecos: {ratio:.2f}x")
        rows["ratio_master_to_ecos"] = ratio
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
