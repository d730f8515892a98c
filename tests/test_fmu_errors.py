"""Bad input to an FMU returns fmi2Error (never fmi2Fatal, never a crash) with a log message
naming the variable, its value and the time; the process goes on and can use new instances.
Every test runs on the pythonfmu and on the native units (``any_fmu_dir``)."""

import math

import numpy as np
import pytest

from varload.cosim.unit import STATUS, Unit, UnitError

ERROR = STATUS.index("Error")


def expect_error(fn, *patterns):
    with pytest.raises(UnitError) as info:
        fn()
    err = info.value
    assert err.status == ERROR, str(err)
    for pattern in patterns:
        assert pattern in str(err), f"{pattern!r} not in {err}"
    return err


@pytest.mark.parametrize(
    "model, params, patterns",
    [
        ("ScaraPlant", {"m4": -1.0}, ["parameter m4 = -1.0", "> 0"]),
        ("ScaraFeedback", {"l1": 0.0}, ["parameter l1 = 0.0"]),
        ("ScaraFeedback", {"lambda1[2]": -4.0}, ["parameter lambda1[2] = -4.0 must be finite and > 0"]),
        ("CraneFeedback", {"lambda_x[3]": 100.0}, ["lambda_x", "not Hurwitz"]),  # each > 0, but not Hurwitz
        ("CranePlant", {"m": -0.5}, ["parameter m = -0.5"]),
        ("CranePlant", {"L0": 0.0}, ["parameter L0 = 0.0 must be finite and > 0"]),
        ("CraneFeedback", {"rho": float("nan")}, ["parameter rho = nan"]),
        ("ScaraReference", {"kind": 7}, ["parameter kind = 7"]),
        ("ScaraPreFilter", {"D[1,2]": 0.5}, ["parameter D[1,2] = 0.5"]),
    ],
)
def test_non_physical_parameter_is_an_error(any_fmu_dir, model, params, patterns):
    with Unit(any_fmu_dir / f"{model}.fmu", "u") as u:
        expect_error(lambda: u.initialize(params), "fmi2ExitInitializationMode", *patterns)
        # a failed unit refuses to step, with the same status
        expect_error(lambda: u.step(0.0, 0.01), "fmi2DoStep", "earlier error")


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_input_is_an_error(any_fmu_dir, value):
    with Unit(any_fmu_dir / "ScaraPlant.fmu", "plant") as u:
        u.initialize()
        u.step(0.0, 0.01)
        expect_error(lambda: u.set({"tau[2]": value}), "fmi2SetReal", f"input tau[2] = {value!r}", "t = 0.01 s")


def test_slack_rope_in_the_feedback_is_an_error_naming_zeta1(any_fmu_dir):
    with Unit(any_fmu_dir / "CraneFeedback.fmu", "feedback") as u:
        u.initialize({"zeta2_0": -2000.0})  # the tension 9.81 N falls through 0 within 5 ms
        expect_error(
            lambda: u.step(0.0, 0.01),
            "fmi2DoStep",
            "crane feedback: rope tension zeta1 = -",
            "must stay > 0 (slack rope)",
        )


def test_rope_reaching_horizontal_during_a_step_is_an_error_with_time(any_fmu_dir):
    with Unit(any_fmu_dir / "CranePlant.fmu", "plant") as u:
        u.initialize()
        u.set({"F": 400.0, "T": 9.81})  # a violent cart push swings the load up
        err = None
        for k in range(1000):
            try:
                u.step(k * 0.01, 0.01)
            except UnitError as e:
                err = e
                break
        assert err is not None and err.status == ERROR, "the rope never reached pi/2"
        assert "rope angle theta" in str(err) and "reached |theta| >= pi/2" in str(err)
        assert f"during the step from t = {err.time!r} s" in str(err)


def test_fixed_parameter_cannot_change_after_initialisation(any_fmu_dir):
    with Unit(any_fmu_dir / "ScaraFeedback.fmu", "fb") as u:
        u.initialize()
        expect_error(lambda: u.set({"m4": 2.0}), "fmi2SetReal", "parameter m4 is fixed")


def test_tunable_load_may_change_between_steps(any_fmu_dir):
    with Unit(any_fmu_dir / "ScaraPlant.fmu", "plant") as u:
        u.initialize()
        u.step(0.0, 0.01)
        u.set({"m4": 4.0})
        u.step(0.01, 0.01)
        assert math.isfinite(u.get(["q[3]"])[0])


def test_errors_reach_the_host_with_logging_off_and_the_process_lives(any_fmu_dir):
    with Unit(any_fmu_dir / "CranePlant.fmu", "quiet", logging_on=False) as u:
        expect_error(lambda: u.initialize({"M": -1.0}), "parameter M = -1.0")
    with Unit(any_fmu_dir / "CranePlant.fmu", "next") as u:  # a fresh instance works normally
        u.initialize()
        u.set({"T": 9.81})  # holds the nominal 1 kg load at rest
        u.step(0.0, 0.01)
        np.testing.assert_allclose(u.get(["xm", "zm"]), [0.0, 2.0], atol=1e-12)
