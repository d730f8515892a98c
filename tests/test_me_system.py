"""The four closed loops with every native unit as Model Exchange, integrated as one ODE
(cosim/me_system.py: no input held), against the monolithic Python loop
(controllers/closed_loop.py, DOP853, rtol = atol = 1e-10): equal to 1e-6 on the plant outputs,
at a Table corner, over 3 s (SCARA: 2 s after the step) and 5 s (crane)."""

import time

import numpy as np
import pytest
from conformance.test_libcosim import OUTPUTS, POINTS
from conformance.test_omsimulator_me import DT, STOP, monolithic

from varload.cosim.me_system import MeSystem
from varload.study.systems import SYSTEMS, machine_of, vertex_parameters

pytestmark = pytest.mark.slow  # four closed loops at rtol 1e-9


def me_run(name, native_dir, **options):
    spec = SYSTEMS[name]
    overrides = vertex_parameters(name, POINTS[machine_of(name)][1])
    parameters = {u: {**spec.parameters.get(u, {}), **overrides.get(u, {})} for u in spec.components}
    system = MeSystem({n: native_dir / f"{m}.fmu" for n, m in spec.components.items()}, spec.connections, parameters)
    try:
        t0 = time.perf_counter()
        res = system.simulate(STOP[machine_of(name)], DT, [f"plant.{o}" for o in OUTPUTS[machine_of(name)]], **options)
        return res, time.perf_counter() - t0, system.evaluations
    finally:
        system.free()


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_model_exchange_loops_equal_the_monolithic_solve(native_dir, fmu_dir, name):
    """BDF (rtol 1e-9) with the system's exact Jacobian from the units' directional derivatives,
    the cheapest solver for the stiff pre-filter loops (DOP853 at rtol 1e-10 agrees to 1e-9 at a
    higher cost: benchmarks/me_loops.py, figures in docs/performance.md)."""
    ref = monolithic(name, fmu_dir)
    res, seconds, n = me_run(name, native_dir, method="BDF", rtol=1e-9, atol=1e-10, jacobian=True)
    y = np.column_stack([res[f"plant.{o}"] for o in OUTPUTS[machine_of(name)]])
    np.testing.assert_allclose(res["time"], ref.t, rtol=0, atol=1e-12)
    assert np.ptp(ref.y, axis=0).max() > 0.09  # the loop moved
    err = np.abs(y - ref.y).max()
    assert err < 1e-6, f"{name}: {err:.2e} ({seconds:.1f} s, {n} evaluations)"
