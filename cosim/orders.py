"""The master's step orders, one small object each; ``Master.run(order=...)`` picks one by name.

What an order may use of the master (the contract): ``units`` ({name: Unit}, in the
master's feedthrough order), ``ports[name]`` (``early_vrs``/``late_vrs`` input references and
``early_src``/``late_src`` their buffer slots), ``_read[name]`` ((reader, first slot, count)
of its outputs), ``buffer`` (one slot per connected value) and ``exchange()`` (Gauss-Seidel
propagation at the current time). It gets the units' ``steppers`` and the ``sequence`` and
answers three calls of the master's loop:

- ``start()`` once after initialisation, before the first recorded point;
- ``before_record()`` at every communication point, to bring ``buffer`` to what is recorded;
- ``advance(t, h)`` to step every unit from t to t + h.

The C kernel (``cosim.kernel``) runs the Gauss-Seidel order's loop itself when it is available.
"""

from __future__ import annotations

import numpy as np


class GaussSeidel:
    """Outputs read in feedthrough order, each unit's inputs set from values of the same time."""

    name = "gauss-seidel"
    uses_kernel = True

    def __init__(self, master, steppers, sequence):
        self.master, self.steppers = master, steppers

    def start(self) -> None:
        pass

    def before_record(self) -> None:
        self.master.exchange()

    def advance(self, t: float, h: float) -> None:
        for step in self.steppers:
            step(t, h)


class _AllInputs:
    """Shared by the orders that set every input of a unit in one call from the buffer."""

    uses_kernel = False

    def __init__(self, master, steppers, sequence):
        self.master, self.steppers = master, steppers
        by_name = dict(zip(master.units, steppers))
        self.ordered = [(n, by_name[n]) for n in sequence]  # once, not per step
        self.write_all = {}
        for n, u in master.units.items():
            port = master.ports[n]
            vrs = port.early_vrs + port.late_vrs
            src = np.concatenate([port.early_src, port.late_src]).astype(int)
            self.write_all[n] = (u.writer(vrs), src) if vrs else (None, src)

    def start(self) -> None:
        self.master.exchange()  # consistent values at t0, as after initialisation

    def before_record(self) -> None:
        pass  # the buffer already holds the values of this communication point


class Jacobi(_AllInputs):
    """libcosim's fixed-step algorithm: every unit gets the inputs of the previous exchange,
    steps, and its outputs are read; then all values move at once."""

    name = "jacobi"

    def __init__(self, master, steppers, sequence):
        super().__init__(master, steppers, sequence)
        self.next = np.empty_like(master.buffer)  # the exchange being filled (no per-step allocation)

    def advance(self, t: float, h: float) -> None:
        m, new = self.master, self.next
        for (n, _), step in zip(m.units.items(), self.steppers):
            write, src = self.write_all[n]
            if write is not None:
                write(m.buffer[src])
            step(t, h)
            read, start, count = m._read[n]
            if count:
                new[start : start + count] = read()
        m.buffer[:] = new


class Sequential(_AllInputs):
    """fmu-manipulation-toolbox's container: the units one after the other in ``sequence``, each
    on the buffer as the units before it left it (their outputs at t + h)."""

    name = "sequential"

    def advance(self, t: float, h: float) -> None:
        m = self.master
        buf = m.buffer
        for n, step in self.ordered:
            write, src = self.write_all[n]
            if write is not None:
                write(buf[src])
            step(t, h)
            read, start, count = m._read[n]
            if count:
                buf[start : start + count] = read()


ORDERS = {o.name: o for o in (GaussSeidel, Jacobi, Sequential)}
