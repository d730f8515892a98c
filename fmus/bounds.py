"""The values a unit's variable may take (``Bound``): declared as min / max in the
modelDescription, checked for every Real parameter by ``VarloadSlave.check_parameters``."""

from __future__ import annotations

import math
from dataclasses import dataclass

from varload.plants import ParameterError, ops


@dataclass(frozen=True)
class Bound:
    """The values a variable may take: finite, and within [low, high] (``open_low`` /
    ``open_high``: the bound itself excluded). The modelDescription declares low as min and high
    as max (FMI's min / max are inclusive: an excluded bound is declared as it is, because the
    unit rejects that value with the same message as any other outside the range).

    Examples
    --------
    >>> POSITIVE.check("m4", 3.0), POSITIVE.text()
    (None, 'finite and > 0')
    >>> Bound(-1.0, 1.0, open_high=True).check("x", 1.0)
    Traceback (most recent call last):
    ...
    plants.common.ParameterError: parameter x = 1.0 must be finite and in [-1.0, 1.0)
    """

    low: float = -math.inf
    high: float = math.inf
    open_low: bool = False
    open_high: bool = False

    def text(self) -> str:
        """What the message says the value must be ("finite and > 0")."""
        if self.low == 0.0 and self.high == math.inf:
            return f"finite and {'>' if self.open_low else '>='} 0"
        if self.low == -math.inf and self.high == math.inf:
            return "finite"
        return (
            f"finite and in {'(' if self.open_low else '['}{self.low!r}, {self.high!r}{')' if self.open_high else ']'}"
        )

    def check(self, name: str, value) -> None:
        """Raise ParameterError "parameter <name> = <value> must be <text>" unless ``value`` is
        in range (``ops.check``: inside the native build's trace, recorded as C guards)."""
        message = f"parameter {name} = {{}} must be {self.text()}"
        if self.low == 0.0 and self.high == math.inf:
            ops.check("finite > 0" if self.open_low else "finite >= 0", value, ParameterError, message, value)
            return
        ops.check("finite", value, ParameterError, message, value)
        if self.low > -math.inf:
            ops.check("> 0" if self.open_low else ">= 0", value - self.low, ParameterError, message, value)
        if self.high < math.inf:
            ops.check("> 0" if self.open_high else ">= 0", self.high - value, ParameterError, message, value)


FINITE = Bound()
POSITIVE = Bound(0.0, open_low=True)  # masses, lengths, gains, time constants
NONNEGATIVE = Bound(0.0)  # frictions, gravity
