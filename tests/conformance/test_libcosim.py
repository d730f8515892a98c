"""Our SSP systems run unchanged in OSP libcosim (libcosimpy) and give our master's answer.

libcosim's fixed-step algorithm is Jacobi: every unit steps on the values of the previous
exchange. Our master run with ``order="jacobi"`` must agree to 1e-9; against the monolithic
continuous loop the Jacobi delay costs O(h), stated per system below.
"""

import numpy as np
import pytest

from varload.controllers.closed_loop import crane_loop, scara_loop
from varload.cosim.master import Master
from varload.plants.crane import CraneParams
from varload.plants.scara import ScaraParams
from varload.study.systems import SYSTEMS, vertex_parameters

from .conftest import require_host

pytestmark = pytest.mark.slow  # third-party host libcosim

H_NS = 10_000_000  # 10 ms in libcosim's nanoseconds
H = 1e-2
POINTS = {
    "scara": [ScaraParams(), ScaraParams(m4=2.0, Fv1=0.8, Fv2=0.2, Fv3=0.08, Fv4=0.02)],
    "crane": [CraneParams(), CraneParams(m=1.6, M=0.6)],
}
OUTPUTS = {"scara": [f"q[{i}]" for i in range(1, 5)], "crane": ["xm", "zm"]}
# max |co-simulation (Jacobi, h = 10 ms) - continuous loop|: measured 9.0e-3 rad (SCARA),
# 4.3e-2 m (crane, m = 1.6, M = 0.6); about twice that as the bound
CONTINUOUS_TOL = {"scara": 0.02, "crane": 0.08}


def run_libcosim(ssp, overrides, outputs, n_steps):
    lc = require_host("libcosim", "libcosimpy")
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    del lc
    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=H_NS)
    for unit, values in overrides.items():
        idx = ex.slave_index_from_instance_name(unit)
        refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
        for name, value in values.items():
            if isinstance(value, bool):
                ex.boolean_initial_value(idx, refs[name], value)
            else:
                ex.real_initial_value(idx, refs[name], float(value))
    obs = CosimObserver.create_time_series()
    ex.add_observer(obs)
    plant = ex.slave_index_from_instance_name("plant")
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(plant)}
    for name in outputs:
        obs.start_time_series(plant, refs[name], CosimVariableType.REAL)
    assert ex.simulate_until(n_steps * H_NS), "libcosim failed to simulate"
    cols = []
    for name in outputs:
        _, _, values = obs.time_series_real_samples(plant, refs[name], 0, n_steps + 1)
        cols.append(np.array(values))
    n = min(len(c) for c in cols)
    return np.column_stack([c[:n] for c in cols])


@pytest.mark.parametrize("name", sorted(SYSTEMS))
@pytest.mark.parametrize("vertex", [0, 1])
def test_libcosim_equals_master_in_jacobi_order(any_ssp_dir, name, vertex):
    ssp_dir = any_ssp_dir
    system = "scara" if name.startswith("scara") else "crane"
    p = POINTS[system][vertex]
    overrides = vertex_parameters(name, p)
    n_steps = int(round(SYSTEMS[name].stop_time / H))
    theirs = run_libcosim(ssp_dir / f"{name}.ssp", overrides, OUTPUTS[system], n_steps)
    with Master(ssp_dir / f"{name}.ssp", overrides, record=[f"plant.{o}" for o in OUTPUTS[system]]) as m:
        res = m.run(n_steps * H, H, order="jacobi")
    ours = np.column_stack([res[f"plant.{o}"] for o in OUTPUTS[system]])
    assert len(theirs) >= n_steps  # libcosim's series holds the points from t0 on
    assert np.abs(ours[: len(theirs)] - theirs).max() < 1e-9
    if "prefilter" not in name:  # the monolithic continuous loop, same vertex
        loop = scara_loop(p) if system == "scara" else crane_loop(p)
        cont = loop.simulate(n_steps * H, H).y
        assert np.abs(ours - cont).max() < CONTINUOUS_TOL[system]
