"""Linearisation from the units' exact Jacobians (cosim/linearise.py, study/linearise.py)."""

import numpy as np
import pytest

from varload.cosim.linearise import UnitJacobian, couple
from varload.machines import MACHINES
from varload.machines.grid import crane_grid, scara_grid
from varload.plants.crane import CraneParams
from varload.plants.scara import ScaraParams
from varload.study.linearise import compare


def lag(a, d=0.0):
    """x' = -a x + u, y = x + d u."""
    return UnitJacobian(["x"], ["u"], ["y"], np.array([[-a]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[d]]))


def test_two_lags_in_a_feedback_loop_give_the_textbook_state_space():
    """u1 = r - y2, u2 = y1: x1' = -x1 - x2 + r, x2' = x1 - 2 x2, y = x1 (by hand)."""
    # u1 = r - y2 needs a gain of -1: a lag with feedthrough -1 and no dynamics in between
    neg = UnitJacobian([], ["u"], ["y"], np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[-1.0]]))
    units = {"a": lag(1.0), "b": lag(2.0), "neg": neg}
    A, B, C, D = couple(
        units, [("b", "y", "neg", "u"), ("neg", "y", "a", "u"), ("a", "y", "b", "u")], [("a", "u")], [("a", "y")]
    )
    np.testing.assert_allclose(A, [[-1.0, -1.0], [1.0, -2.0]])
    np.testing.assert_allclose(B, [[1.0], [0.0]])
    np.testing.assert_allclose(C, [[1.0, 0.0]])
    np.testing.assert_allclose(D, [[0.0]])


def test_feedthrough_is_eliminated_and_an_algebraic_loop_refused():
    """y1 = x1 + 0.5 u1 with u1 = r: D = 0.5; two feedthrough units in a ring have no solution."""
    _, _, C, D = couple({"a": lag(1.0, 0.5)}, [], [("a", "u")], [("a", "y")])
    assert D[0, 0] == 0.5 and C[0, 0] == 1.0
    ring = {"a": lag(1.0, 1.0), "b": lag(1.0, 1.0)}
    with pytest.raises(ArithmeticError, match="algebraic loop"):
        couple(ring, [("a", "y", "b", "u"), ("b", "y", "a", "u")], [], [("a", "y")])


@pytest.mark.parametrize("machine", ["scara", "crane"])
def test_fmu_jacobians_give_the_designs_linearisation(native_dir, machine):
    """A, B, C of the set-point loops from the ME units' directional derivatives equal the
    design's central differences (their error ~1e-10) to 1e-9, at five grid vertices and both
    operating points."""
    grid, nominal = (scara_grid(), ScaraParams()) if machine == "scara" else (crane_grid(), CraneParams())
    vertices = list(grid.params(nominal))[:5]
    for y_star in MACHINES[machine].operating_point.values():
        assert compare(machine, native_dir, vertices, y_star) < 1e-9
