"""study.metrics, the main job's per-run reduce, against closed forms: M's step response
(eq 20, second order) and errors of made-up trajectories whose worst, mean and RMS are known."""

import numpy as np
import pytest

from varload.machines import MACHINES, SCARA_STEP
from varload.study import metrics
from varload.study.metrics import OUTPUTS


def m_step(t, a, t_step, w, xi):
    """a (1 - e^(-xi w tau) (cos(wd tau) + xi / sqrt(1 - xi^2) sin(wd tau))), tau = t - t_step >= 0."""
    tau = np.clip(t - t_step, 0.0, None)
    wd = w * np.sqrt(1 - xi**2)
    return a * (1 - np.exp(-xi * w * tau) * (np.cos(wd * tau) + xi / np.sqrt(1 - xi**2) * np.sin(wd * tau)))


@pytest.mark.parametrize("h", [1e-3, 1e-2])
def test_model_response_is_the_exact_step_response_of_eq_20(h):
    model = MACHINES["scara"].model  # omega_m = 2, xi_m = 0.8
    t = h * np.arange(int(round(10.0 / h)) + 1)
    r = np.where(t >= 1.0, 0.7, 0.0)  # held between samples: the step is exact at t = 1
    got = metrics.model_response(t, r, model)
    assert np.abs(got - m_step(t, 0.7, 1.0, model.omega_m, model.xi_m)).max() < 1e-13


def scara_result(t, offsets):
    """Outputs = the paper's step plus offsets[k] (t) per joint."""
    out = np.empty(t.size, dtype=[("time", float)] + [(n, float) for n in OUTPUTS["scara"]])
    out["time"] = t
    for k, name in enumerate(OUTPUTS["scara"]):
        out[name] = np.where(t >= 1.0, SCARA_STEP[k], 0.0) + offsets[k](t)
    return out


def test_vertex_metrics_of_known_errors():
    t = 1e-3 * np.arange(10001)
    offsets = [
        lambda t: 0.02 * np.ones_like(t),
        lambda t: 0.05 * np.sin(2 * np.pi * t),
        lambda t: np.where(t > 9.5, -0.3, 0.0),
        lambda t: 1e-3 * t,
    ]
    got = metrics.vertex_metrics("scara", scara_result(t, offsets))
    col = metrics.column
    q = OUTPUTS["scara"]
    # a constant 0.02: worst, RMS and mean 0.02 from 3 s on; the end error 0.02
    assert got[col("worst", q[0])] == pytest.approx(0.02, abs=1e-15)
    assert got[col("ms", q[0])] == pytest.approx(4e-4, rel=1e-12)
    assert got[col("bias", q[0])] == pytest.approx(0.02, rel=1e-12)
    # a sinusoid over whole periods from 3 s to 10 s: worst 0.05, mean square 0.05^2 / 2, mean ~ 0
    assert got[col("worst", q[1])] == pytest.approx(0.05, rel=1e-9)
    assert got[col("ms", q[1])] == pytest.approx(0.05**2 / 2, rel=1e-3)
    assert abs(got[col("bias", q[1])]) < 1e-5
    # a jump at 9.5 s: the worst and the end error are the jump; the mean is its share of the window
    assert got[col("worst", q[2])] == pytest.approx(0.3) and got[col("end", q[2])] == pytest.approx(0.3)
    assert got[col("bias", q[2])] == pytest.approx(-0.3 * 500 / 7001, rel=1e-12)
    # a ramp: the worst at the end, 1e-2
    assert got[col("worst", q[3])] == pytest.approx(1e-2, rel=1e-12)
    # to M: y - M y_r, against the closed form of M's step response
    model = MACHINES["scara"].model
    for k, name in enumerate(q):
        y = np.where(t >= 1.0, SCARA_STEP[k], 0.0) + offsets[k](t)
        e_m = y - m_step(t, SCARA_STEP[k], 1.0, model.omega_m, model.xi_m)
        assert got[col("worst_M", name)] == pytest.approx(np.abs(e_m).max(), rel=1e-9)
        assert got[col("ms_M", name)] == pytest.approx(np.mean(e_m**2), rel=1e-9)


def test_summary_combines_the_rows_and_a_failed_run_counts_as_infinite():
    t = 1e-2 * np.arange(1001)
    runs = []
    for i, c in enumerate((0.01, -0.03, 0.02)):
        res = scara_result(t, [lambda t, c=c: c * np.ones_like(t)] * 4)
        runs.append(({"key": f"v{i}", "status": "ok", **metrics.vertex_metrics("scara", res)}, res))
    runs.append(({"key": "v3", "status": "failed"}, None))
    s = metrics.summary("scara", runs)
    e = s["plant.q[2]"]
    assert s["vertices_ok"] == 3
    assert e["worst_to_reference"] == pytest.approx(0.03) and e["offset_at_end"] == pytest.approx(0.03)
    assert e["rms_to_reference"] == pytest.approx(np.sqrt((0.01**2 + 0.03**2 + 0.02**2) / 3), rel=1e-12)
    assert e["spread"] == pytest.approx(0.05, rel=1e-12) and e["spread_at_3s"] == pytest.approx(0.05, rel=1e-12)
    data = metrics.per_vertex(runs, "scara")
    assert data["failed"] == 1 and data["plant.q[1]"]["worst"][-1] == np.inf
    assert data["plant.q[1]"]["worst"][:3] == pytest.approx([0.01, 0.03, 0.02])


def test_an_index_without_the_metrics_says_what_to_do():
    with pytest.raises(ValueError, match=r"run v7: its index row has no worst\(plant.q\[1\]\).*without --resume"):
        metrics.per_run([{"key": "v7", "status": "ok"}], "scara", "worst")


@pytest.mark.parametrize(
    "step, horizons, expected",
    [
        (1e-3, [10.0, 20.0, 60.0], 1e-2),
        (1e-2, [10.0, 20.0, 60.0], 1e-2),
        (5e-2, [10.0, 20.0], 5e-2),
        (8e-4, [10.0, 20.0, 60.0], 8e-3),  # 12 steps (9.6 ms) would not divide 10 s: 10 do
        (1.6e-3, [10.0, 20.0, 60.0], 8e-3),
        (1e-2, [4.0, 8.0], 1e-2),
        (3e-3, [0.999], 9e-3),
        (3e-3, [0.996], 6e-3),
        (7e-3, [0.7], 7e-3),
    ],
)
def test_the_default_output_interval_divides_every_horizon(step, horizons, expected):
    from varload.study.reproduce import output_interval

    got = output_interval(step, horizons)
    assert got == pytest.approx(expected, rel=1e-12)
    for h in horizons:
        assert abs(h / got - round(h / got)) < 1e-9 * h / got or got == step


def test_a_given_output_interval_is_checked():
    from varload.study.reproduce import output_interval

    assert output_interval(1e-3, [10.0], 5e-3) == 5e-3
    with pytest.raises(ValueError, match="not a positive multiple of the step"):
        output_interval(1e-3, [10.0], 2.5e-3)
    with pytest.raises(ValueError, match="does not divide the horizons"):
        output_interval(1e-3, [10.0], 3e-3)
