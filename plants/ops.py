"""Scalar operations and guards that run on floats and on sympy symbols alike.

The model equations in ``plants`` and ``controllers`` are written once, with these functions
where a backend matters (``sin``, ``cos``, the checks that raise). On floats they are
``math`` and plain comparisons: the pythonfmu units and the monolithic loop run them. Inside
``trace()`` the same code runs on sympy symbols, and every guard is *recorded* instead of
tested: ``fmus/native`` turns the expressions and the guards into the C of the native units.
sympy is imported only when a symbol arrives (the FMUs never need it).

Examples
--------
>>> sin(0.0), positive(2.0, ValueError, "x = {} must be > 0", 2.0)
(0.0, None)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# the guards recorded by the active trace() (None: evaluate them)
_recording: list | None = None


@dataclass(frozen=True)
class Guard:
    """A check the model makes: ``value`` must satisfy ``test``, else ``error(message)``.

    ``test`` is one of ``"> 0"``, ``">= 0"``, ``"finite > 0"``, ``"finite >= 0"``, ``"finite"``,
    ``"== 0"``; ``message``
    has one ``{}`` per entry of ``args``, each shown as Python's repr of a float.
    """

    test: str
    value: object
    error: type
    message: str
    args: tuple


class trace:
    """Record the guards evaluated inside the block (``with trace() as guards: ...``)."""

    def __enter__(self) -> list[Guard]:
        global _recording
        self._outer, self.guards = _recording, []
        _recording = self.guards
        return self.guards

    def __exit__(self, *exc):
        global _recording
        _recording = self._outer
        return False


def _elsewhere(x, name):
    """sin/cos of what is not a real number: a sympy expression, or numpy's complex (tests)."""
    if type(x).__module__.startswith("sympy"):
        import sympy  # build time only: the native units' generator

        return getattr(sympy, name)(x)
    import numpy as np

    return getattr(np, name)(x)


def sin(x):
    return math.sin(x) if isinstance(x, (float, int)) else _elsewhere(x, "sin")


def cos(x):
    return math.cos(x) if isinstance(x, (float, int)) else _elsewhere(x, "cos")


def _passes(test: str, value) -> bool:
    if isinstance(value, complex):  # a complex-step derivative (tests): the real part is the value
        value = value.real
    if test == "== 0":
        return value == 0.0
    finite = math.isfinite(value) if test.startswith("finite") else True
    if test == "finite":
        return finite
    return finite and (value > 0.0 if test.endswith("> 0") else value >= 0.0)


def is_symbol(x) -> bool:
    """True for a sympy expression (a traced value), False for numbers and numpy values."""
    return type(x).__module__.startswith("sympy")


def real(x):
    """float(x) for a number; a traced value as it is (the parameter dataclasses use it)."""
    return x if is_symbol(x) else float(x)


def vector(x):
    """A 1-D float array, or an object array when it holds traced values."""
    import numpy as np

    arr = np.asarray(x, dtype=object).reshape(-1)
    if any(is_symbol(v) for v in arr):
        return arr
    return np.asarray(x, dtype=float).reshape(-1)


def select(condition, if_true, if_false):
    """``if_true if condition else if_false``; on traced values a Piecewise (a Boolean
    parameter's symbol counts as true when it is not 0)."""
    if not is_symbol(condition):
        return if_true if condition else if_false
    import sympy

    if not isinstance(condition, sympy.logic.boolalg.Boolean):
        condition = sympy.Ne(condition, 0)
    return sympy.Piecewise((if_true, condition), (if_false, True))


def check(test: str, value, error: type, message: str, *args) -> None:
    """Raise ``error(message.format(*reprs))`` unless ``value`` passes ``test`` (NaN never
    passes); inside ``trace()`` record the guard instead."""
    if _recording is not None and is_symbol(value):
        _recording.append(Guard(test, value, error, message, args))
        return None
    if not _passes(test, value):
        raise error(message.format(*(repr(float(a)) for a in args)))
    return None


def positive(value, error: type, message: str, *args) -> None:
    """``check("> 0", ...)``: the value must be > 0 (the common case)."""
    return check("> 0", value, error, message, *args)
