"""The Gauss-Seidel step loop in C (``kernel.c``), compiled once per machine and cached.

A Python loop makes four to six ctypes calls and the buffer gathers per macro step even when the
FMUs cost nothing; the same loop in C costs a small fraction of that
(``python benchmarks/two_fmu_loop.py``; figures in docs/performance.md). ``Master.run`` uses it
for ``order="gauss-seidel"`` when it is available and falls back to its Python loop otherwise
(no C compiler, or ``VARLOAD_NO_KERNEL=1``); both give bit-identical results
(tests/test_kernel.py).

The library is built with ``cc`` into ``$VARLOAD_CACHE`` (``cosim.ccache``), named by the hash of
its source, written atomically (parallel workers may race to build it).
"""

from __future__ import annotations

import ctypes
import os
from ctypes import POINTER, c_double, c_int, c_long, c_size_t, c_uint, c_void_p
from pathlib import Path

import numpy as np

from .ccache import CompileError, compiled

SOURCE = Path(__file__).with_name("kernel.c")
CALLS = {1: "SetReal", 2: "GetReal", 3: "DoStep"}


class UnitT(ctypes.Structure):
    _fields_ = [
        ("component", c_void_p),
        ("set_real", c_void_p),
        ("get_real", c_void_p),
        ("do_step", c_void_p),
        ("n_early", c_size_t),
        ("early_vr", POINTER(c_uint)),
        ("early_src", POINTER(c_long)),
        ("n_late", c_size_t),
        ("late_vr", POINTER(c_uint)),
        ("late_src", POINTER(c_long)),
        ("n_out", c_size_t),
        ("out_vr", POINTER(c_uint)),
        ("out_start", c_long),
    ]


class FailureT(ctypes.Structure):
    _fields_ = [("k", c_long), ("unit", c_int), ("call", c_int), ("status", c_int)]


SIGNATURES = {  # kernel.c's functions (each returns 0 or the failing call's fmi2Status)
    "run_gauss_seidel": [
        POINTER(UnitT),  # units
        c_int,  # n_units
        POINTER(c_double),  # buf
        POINTER(c_double),  # scratch
        c_double,  # t0
        c_double,  # h
        c_long,  # k0
        c_long,  # k1
        c_long,  # n
        POINTER(c_long),  # rec
        c_size_t,  # n_rec
        POINTER(c_double),  # data
        POINTER(FailureT),  # f
    ],
    "exchange_gauss_seidel": [POINTER(UnitT), c_int, POINTER(c_double), POINTER(c_double), POINTER(FailureT)],
}

_LIB: ctypes.CDLL | None | bool = False  # False: not tried yet; None: unavailable


def library() -> ctypes.CDLL | None:
    """The compiled kernel, or None when it cannot be had (then the master loops in Python)."""
    global _LIB
    if os.environ.get("VARLOAD_NO_KERNEL") == "1":
        return None
    if _LIB is not False:
        return _LIB
    _LIB = None
    try:
        target = compiled("kernel", [SOURCE], ["-O2"])
    except (CompileError, OSError):  # no compiler, or no cache folder: the master loops in Python
        return None
    lib = ctypes.CDLL(str(target))
    for name, argtypes in SIGNATURES.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = c_int, argtypes
    _LIB = lib
    return lib


def _ptr(arr: np.ndarray, ctype):
    return arr.ctypes.data_as(POINTER(ctype))


class GaussSeidelKernel:
    """The C loop prepared for one master: units in feedthrough order, their value references,
    buffer slots and FMI function pointers (the arrays are kept alive here).

    What it reads of the master (the contract; ``cosim.orders`` lists the orders' part):
    ``order`` (unit names in feedthrough order), ``units`` (``Unit.c_entry_points()``),
    ``ports[name]`` (``early_vrs``/``early_src``, ``late_vrs``/``late_src``: inputs set before /
    after the unit's outputs are read, and their buffer slots), ``outputs[name]`` (its connected
    outputs, contiguous in the buffer from ``slot[(name, first output)]``), ``record_slots`` and
    ``buffer``. ``run`` leaves ``buffer`` as the Python Gauss-Seidel loop would.
    """

    def __init__(self, master, lib: ctypes.CDLL):
        self.lib, self.master = lib, master
        self.names = list(master.order)
        self._keep = []
        self.units = (UnitT * len(self.names))()
        width = 1
        for j, name in enumerate(self.names):
            unit, port = master.units[name], master.ports[name]
            outs = master.outputs[name]
            u = self.units[j]
            u.component, u.set_real, u.get_real, u.do_step = unit.c_entry_points()
            for prefix, vrs, src in (("early", port.early_vrs, port.early_src), ("late", port.late_vrs, port.late_src)):
                vr = np.ascontiguousarray(vrs, dtype=np.uintc)
                sl = np.ascontiguousarray(src, dtype=np.int_)
                self._keep += [vr, sl]
                setattr(u, f"n_{prefix}", len(vr))
                setattr(u, f"{prefix}_vr", _ptr(vr, c_uint))
                setattr(u, f"{prefix}_src", _ptr(sl, c_long))
                width = max(width, len(vr))
            out_vr = np.ascontiguousarray([v.valueReference for v in outs], dtype=np.uintc)
            self._keep.append(out_vr)
            u.n_out = len(out_vr)
            u.out_vr = _ptr(out_vr, c_uint)
            u.out_start = master.slot[(name, outs[0].name)] if outs else 0
        self.scratch = np.empty(width)
        self.rec = np.ascontiguousarray(master.record_slots, dtype=np.int_)
        # the arrays every call passes, as pointers made once (the master's buffer is not
        # reallocated: reset fills it in place)
        self._args = (_ptr(self.scratch, c_double), _ptr(self.rec, c_long))
        self._buf = None

    def _buffer(self):
        buf = self.master.buffer
        assert buf.flags.c_contiguous and buf.dtype == np.float64
        if self._buf is None or self._buf[0] is not buf:
            self._buf = (buf, _ptr(buf, c_double))
        return self._buf[1]

    def _raise(self, fail: FailureT, t: float | None = None):
        """The ``UnitError`` of the failed call, at ``t`` (None: the unit's own time)."""
        from .unit import UnitError

        name = self.names[fail.unit]
        unit = self.master.units[name]
        if t is not None:
            unit.time = t
        return UnitError(name, CALLS[fail.call], fail.status, unit.time, unit.log_text(1))

    def exchange(self) -> None:
        """``Master.exchange`` in one C call; raises ``UnitError`` as the Python exchange does,
        naming the unit and the call."""
        fail = FailureT()
        args = (self.units, len(self.names), self._buffer(), self._args[0], ctypes.byref(fail))
        if self.lib.exchange_gauss_seidel(*args) > 1:
            raise self._raise(fail)

    def run(self, data: np.ndarray, t0: float, h: float, n: int, chunk: int | None = None, on_chunk=None) -> int:
        """Fill ``data[:, 1:]`` for the points 0..n; returns the number of rows recorded.

        On the first failing call raises ``UnitError`` (from cosim.unit) with ``recorded``
        set to the rows that hold a completed exchange."""
        buf = self._buffer()
        scratch, rec = self._args
        rows = np.empty((n + 1, len(self.rec)))
        fail = FailureT()
        k0, step = 0, (n + 1 if chunk is None else chunk)
        while k0 <= n:
            k1 = min(n, k0 + step - 1)
            status = self.lib.run_gauss_seidel(
                self.units,
                len(self.names),
                buf,
                scratch,
                t0,
                h,
                k0,
                k1,
                n,
                rec,
                len(self.rec),
                _ptr(rows[k0:], c_double),
                ctypes.byref(fail),
            )
            if status > 1:
                k = fail.k
                recorded = k + 1 if fail.call == 3 else k
                data[:recorded, 1:] = rows[:recorded]
                err = self._raise(fail, float(t0 + h * k))
                err.recorded = recorded
                raise err
            if on_chunk is not None:
                on_chunk(k1 - k0 + (0 if k1 == n else 1))
            k0 = k1 + 1
        data[:, 1:] = rows
        end = float(t0 + h * n)
        for u in self.master.units.values():
            u.time = end
        return n + 1
