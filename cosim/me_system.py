"""Model Exchange units integrated together: one ODE over all their states, solved by scipy.

The units of a system (e.g. an SSP's closed loop) are instantiated as Model Exchange
(``cosim.linearise.MeInstance``); at each evaluation every unit gets the time and its slice of
the state, the connections are propagated output -> input until nothing changes (feedthrough
chains without algebraic loops settle in at most one pass per unit), and the derivatives are
stacked. The units' time events (the reference's step) split the integration; a stiff method
gets the exact Jacobian of the whole system from the units' directional derivatives
(``cosim.linearise.couple``). No input is held: this is the continuous system, not a
co-simulation of it.
"""

from __future__ import annotations

import ctypes

import numpy as np
from scipy.integrate import solve_ivp

from .linearise import MeInstance, couple


class MeSystem:
    """Units (name -> FMU path) with their parameters and connections (from, output, to, input)."""

    def __init__(self, fmus: dict, connections, parameters: dict | None = None, t0: float = 0.0):
        self.units = {name: MeInstance(path, (parameters or {}).get(name, {}), t0) for name, path in fmus.items()}
        self.connections = list(connections)
        self.slices, start = {}, 0
        for name, unit in self.units.items():
            self.slices[name] = slice(start, start + len(unit.states))
            start += len(unit.states)
        self.n = start
        self.evaluations = 0

    def state(self) -> np.ndarray:
        return np.concatenate([u.get(u.states) for u in self.units.values()] or [np.zeros(0)])

    def _at(self, t, z):
        for name, unit in self.units.items():
            unit.fmu.setTime(t)
            x = z[self.slices[name]]
            if x.size:
                unit.fmu.setContinuousStates((x.size * ctypes.c_double)(*x), x.size)
        for _ in range(len(self.units)):
            moved = False
            for a, out, b, inp in self.connections:
                value = self.units[a].get([out])[0]
                if self.units[b].get([inp])[0] != value:
                    self.units[b].set({inp: value})
                    moved = True
            if not moved:
                return
        raise ArithmeticError("the connections did not settle: an algebraic loop")

    def derivative(self, t, z) -> np.ndarray:
        self.evaluations += 1
        self._at(t, z)
        parts = []
        for unit in self.units.values():
            n = len(unit.states)
            dx = (n * ctypes.c_double)()
            if n:
                unit.fmu.getDerivatives(dx, n)
            parts.append(np.array(dx[:]))
        return np.concatenate(parts)

    def jacobian(self, t, z) -> np.ndarray:
        """d(derivative)/dz of the whole system, from the units' directional derivatives."""
        self._at(t, z)
        A, *_ = couple({n: u.jacobian() for n, u in self.units.items()}, self.connections, [], [])
        return A

    def next_event(self, t) -> float | None:
        """Enter event mode at t, update, return to continuous time; the next time event after t."""
        times = []
        for unit in self.units.values():
            unit.fmu.enterEventMode()
            unit.fmu.setTime(t)
            *_, defined, next_time = unit.fmu.newDiscreteStates()
            unit.fmu.enterContinuousTimeMode()
            if defined and next_time > t:
                times.append(next_time)
        return min(times) if times else None

    def simulate(self, stop: float, dt: float, record, *, method="DOP853", rtol=1e-10, atol=1e-10, jacobian=False):
        """{"time": grid, name: values} for ``record`` ("unit.variable"), sampled every dt."""
        times = dt * np.arange(int(round(stop / dt)) + 1)
        z, t, rows = self.state(), 0.0, {}
        event = self.next_event(0.0)
        while t < stop:
            b = min(event, stop) if event is not None else stop
            grid = times[(times >= t) & (times <= b)]
            extra = {"jac": self.jacobian} if jacobian else {}
            sol = solve_ivp(
                self.derivative,
                (t, b),
                z,
                method=method,
                rtol=rtol,
                atol=atol,
                t_eval=grid,
                dense_output=False,
                **extra,
            )
            if not sol.success:
                raise ArithmeticError(f"Model Exchange system: {sol.message} on [{t}, {b}]")
            for tk, zk in zip(sol.t, sol.y.T):
                if tk == b and b != stop:
                    continue  # the event's time is sampled after the event
                self._at(tk, zk)
                rows[round(tk, 12)] = [self._get(name) for name in record]
            z, t = sol.y[:, -1], b
            if b < stop:
                event = self.next_event(b)
        self._at(t, z)
        rows[round(t, 12)] = [self._get(name) for name in record]
        out = {"time": times}
        data = np.array([rows[round(tk, 12)] for tk in times])
        out.update({name: data[:, k] for k, name in enumerate(record)})
        return out

    def _get(self, name):
        unit, variable = name.split(".", 1)
        return self.units[unit].get([variable])[0]

    def free(self):
        for unit in self.units.values():
            unit.free()
