"""Linearise a system of Model Exchange units from their exact directional derivatives.

Each unit at the operating point is a ``UnitJacobian``: x' = A x + B u, y = C x + D u in the
deviations of its continuous states x, inputs u and outputs y, every block read from the FMU
with fmi2GetDirectionalDerivative (one call per known: a column). Connected units satisfy
u = P y + Q r (r: the system's external inputs); eliminating y, with feedthrough allowed as
long as it makes no algebraic loop (I - D P invertible), gives the system's (A, B, C, D).
"""

from __future__ import annotations

import ctypes
import tempfile
from dataclasses import dataclass

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model


@dataclass(frozen=True)
class UnitJacobian:
    """One unit linearised: names of its states, inputs and outputs, and the four blocks."""

    states: list
    inputs: list
    outputs: list
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


def _directional(fmu, unknowns, knowns) -> np.ndarray:
    cols = [np.array(fmu.getDirectionalDerivative(unknowns, [k], [1.0])) for k in knowns]
    return np.column_stack(cols) if cols else np.zeros((len(unknowns), 0))


class MeInstance:
    """A native unit instantiated for Model Exchange (fmpy), in continuous-time mode at t."""

    def __init__(self, path, parameters: dict, t: float = 0.0):
        self.md = read_model_description(str(path))
        self._dir = tempfile.TemporaryDirectory(prefix="varload_linearise_")
        self.fmu = FMU2Model(
            guid=self.md.guid,
            unzipDirectory=extract(str(path), self._dir.name),
            modelIdentifier=self.md.modelExchange.modelIdentifier,
            instanceName="linearise",
        )
        self.fmu.instantiate()
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu.setupExperiment(startTime=t)
        self.fmu.enterInitializationMode()
        types = {v.name: v.type for v in self.md.modelVariables}
        for name, value in parameters.items():
            if types[name] == "Boolean":
                self.fmu.setBoolean([self.vr[name]], [bool(value)])
            elif types[name] == "Integer":
                self.fmu.setInteger([self.vr[name]], [int(value)])
            else:
                self.fmu.setReal([self.vr[name]], [float(value)])
        self.fmu.exitInitializationMode()
        self.fmu.newDiscreteStates()
        self.fmu.enterContinuousTimeMode()
        self.states = [d.variable.derivative.name for d in self.md.derivatives]
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]

    def set(self, values: dict):
        states = {n: v for n, v in values.items() if n in self.states}
        if states:
            x = np.array(self.fmu.getReal([self.vr[n] for n in self.states]))
            for n, v in states.items():
                x[self.states.index(n)] = v
            self.fmu.setContinuousStates((len(x) * ctypes.c_double)(*x), len(x))
        others = {n: v for n, v in values.items() if n not in states}
        if others:
            self.fmu.setReal([self.vr[n] for n in others], [float(v) for v in others.values()])

    def get(self, names) -> np.ndarray:
        return np.array(self.fmu.getReal([self.vr[n] for n in names]))

    def jacobian(self) -> UnitJacobian:
        """The four blocks at the current point, from the FMU's directional derivatives."""
        der = [self.vr[f"der({s})"] for s in self.states]
        outs, xs, us = ([self.vr[n] for n in names] for names in (self.outputs, self.states, self.inputs))
        return UnitJacobian(
            list(self.states),
            list(self.inputs),
            list(self.outputs),
            _directional(self.fmu, der, xs),
            _directional(self.fmu, der, us),
            _directional(self.fmu, outs, xs),
            _directional(self.fmu, outs, us),
        )

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        self._dir.cleanup()


def couple(units: dict, connections, inputs, outputs):
    """(A, B, C, D) of the connected system.

    Parameters
    ----------
    units : dict
        name -> UnitJacobian.
    connections : list of (unit, output, unit, input)
        Every input not connected and not in ``inputs`` is held (zero deviation).
    inputs, outputs : list of (unit, variable)
        The system's external inputs r (each drives that unit input) and its outputs.

    Returns
    -------
    tuple of ndarray
        A (n, n), B (n, m), C (p, n), D (p, m) with the states in the order of ``units``.
    """
    names = list(units)
    sx, su, sy = {}, {}, {}  # (unit, variable) -> index in the stacked x, u, y
    for n in names:
        for kind, index in (("states", sx), ("inputs", su), ("outputs", sy)):
            for v in getattr(units[n], kind):
                index[(n, v)] = len(index)
    nx, nu, ny = len(sx), len(su), len(sy)

    def blocks(attr, rows, cols):
        M = np.zeros((rows, cols))
        for n in names:
            J, unit = getattr(units[n], attr), units[n]
            r = [
                {"A": sx, "B": sx, "C": sy, "D": sy}[attr][(n, v)]
                for v in (unit.states if attr in "AB" else unit.outputs)
            ]
            c = [
                {"A": sx, "C": sx, "B": su, "D": su}[attr][(n, v)]
                for v in (unit.states if attr in "AC" else unit.inputs)
            ]
            M[np.ix_(r, c)] = J
        return M

    A, B, C, D = blocks("A", nx, nx), blocks("B", nx, nu), blocks("C", ny, nx), blocks("D", ny, nu)
    P, Q = np.zeros((nu, ny)), np.zeros((nu, len(inputs)))
    for a, y, b, u in connections:
        P[su[(b, u)], sy[(a, y)]] = 1.0
    for k, key in enumerate(inputs):
        Q[su[key], k] = 1.0
    M = np.eye(ny) - D @ P
    if np.linalg.cond(M) > 1e12:
        raise ArithmeticError("the connections close an algebraic loop through feedthrough (I - D P singular)")
    Y_x, Y_r = np.linalg.solve(M, C), np.linalg.solve(M, D @ Q)  # y = Y_x x + Y_r r
    A_sys, B_sys = A + B @ P @ Y_x, B @ (P @ Y_r + Q)
    pick = [sy[key] for key in outputs]
    return A_sys, B_sys, Y_x[pick], Y_r[pick]
