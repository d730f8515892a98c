"""A native unit's Model Exchange interface driven through fmpy's FMU2Model / FMU3Model, FMI 2
and FMI 3 behind one small API (tests only): instantiate, initialise, set states and inputs,
read derivatives, outputs, indicators and directional derivatives."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model

DOUBLES = ctypes.POINTER(ctypes.c_double)


class MeUnit:
    """One Model Exchange instance of ``fmu`` (an FMU, unzipped into ``tmp``, or its unzipped folder)."""

    def __init__(self, fmu, tmp, name="me"):
        self.md = read_model_description(str(fmu))
        self.fmi3 = self.md.fmiVersion.startswith("3")
        self.messages: list[str] = []
        self.log: list[tuple[int, str]] = []  # (status, message) of every message
        directory = str(fmu) if Path(fmu).is_dir() else extract(str(fmu), str(tmp))  # a folder: unzipped already
        cls = FMU3Model if self.fmi3 else FMU2Model
        token = {"guid": self.md.instantiationToken if self.fmi3 else self.md.guid}
        self.fmu = cls(
            unzipDirectory=directory, modelIdentifier=self.md.modelExchange.modelIdentifier, instanceName=name, **token
        )
        if self.fmi3:

            def log3(env, status, category, message):
                self.messages.append(message.decode())
                self.log.append((status, message.decode()))

            self._log3 = log3
            self.fmu.instantiate(logMessage=log3)
        else:
            from fmpy.fmi2 import (
                calloc,
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
                free,
            )

            def log(env, instance, status, category, message):
                self.messages.append(message.decode())
                self.log.append((status, message.decode()))

            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = fmi2CallbackLoggerTYPE(log)
            self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self.fmu.instantiate(callbacks=self._callbacks)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.states = [
            v.name
            for v in self.md.modelVariables
            if v.causality == "local" and self.variables.get(f"der({v.name})") is not None
        ]
        self.derivatives = [f"der({s})" for s in self.states]
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.nx, self.nz = len(self.states), self.md.numberOfEventIndicators

    # -- values -------------------------------------------------------------------------------
    def set(self, values: dict):
        reals = {n: v for n, v in values.items() if self.variables[n].type in ("Real", "Float64")}
        others = {n: v for n, v in values.items() if n not in reals}
        if reals:
            vrs, vals = [self.vr[n] for n in reals], [float(v) for v in reals.values()]
            (self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal)(vrs, vals)
        for n, v in others.items():
            kind = self.variables[n].type
            if kind == "Boolean":
                self.fmu.setBoolean([self.vr[n]], [bool(v)])
            else:
                (self.fmu.setInt32 if self.fmi3 else self.fmu.setInteger)([self.vr[n]], [int(v)])

    def get(self, names) -> np.ndarray:
        vrs = [self.vr[n] for n in names]
        return np.array((self.fmu.getFloat64 if self.fmi3 else self.fmu.getReal)(vrs))

    def initialize(self, parameters=None, start=0.0):
        if not self.fmi3:
            self.fmu.setupExperiment(startTime=start)
        if parameters:
            self.set(parameters)
        self.fmu.enterInitializationMode(**({"startTime": start} if self.fmi3 else {}))
        self.fmu.exitInitializationMode()
        return self.event_update()

    def event_update(self):
        """One event iteration; returns the next time event (or None)."""
        if self.fmi3:
            *_, defined, next_time = self.fmu.updateDiscreteStates()
        else:
            *_, defined, next_time = self.fmu.newDiscreteStates()
        return next_time if defined else None

    def continuous(self):
        self.fmu.enterContinuousTimeMode()

    def get_states(self) -> np.ndarray:
        x = np.zeros(self.nx)
        self.fmu.getContinuousStates(x.ctypes.data_as(DOUBLES), self.nx)
        return x

    def set_states(self, x):
        x = np.ascontiguousarray(x, dtype=float)
        self.fmu.setContinuousStates(x.ctypes.data_as(DOUBLES), self.nx)

    def get_derivatives(self) -> np.ndarray:
        dx = np.zeros(self.nx)
        (self.fmu.getContinuousStateDerivatives if self.fmi3 else self.fmu.getDerivatives)(
            dx.ctypes.data_as(DOUBLES), self.nx
        )
        return dx

    def get_indicators(self) -> np.ndarray:
        z = np.zeros(self.nz)
        self.fmu.getEventIndicators(z.ctypes.data_as(DOUBLES), self.nz)
        return z

    def directional(self, unknowns, knowns, seed) -> np.ndarray:
        u, k = [self.vr[n] for n in unknowns], [self.vr[n] for n in knowns]
        return np.array(self.fmu.getDirectionalDerivative(u, k, list(map(float, seed))))

    def jacobian(self, unknowns, knowns) -> np.ndarray:
        """d unknowns / d knowns, one directional derivative per known (a unit seed)."""
        return (
            np.column_stack([self.directional(unknowns, [k], [1.0]) for k in knowns])
            if knowns
            else np.zeros((len(unknowns), 0))
        )

    def renew(self):
        """Free the instance and instantiate a new one from the same loaded library (fmpy's
        freeInstance would unload it)."""
        (self.fmu.fmi3FreeInstance if self.fmi3 else self.fmu.fmi2FreeInstance)(self.fmu.component)
        if self.fmi3:
            self.fmu.instantiate(logMessage=self._log3)
        else:
            self.fmu.instantiate(callbacks=self._callbacks)

    def free(self):
        try:
            self.fmu.terminate()
        except Exception:  # an instance in the error state: FreeInstance still releases it
            pass
        self.fmu.freeInstance()
