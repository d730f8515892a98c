"""What both plants share: the errors they raise and the description of an uncertain parameter."""

from __future__ import annotations

from dataclasses import dataclass

from . import ops


class ParameterError(ValueError):
    """A parameter value that makes the model meaningless (negative mass, zero length, NaN)."""


class SingularityError(ArithmeticError):
    """The state reached a point where the model or the linearising feedback is undefined.

    Raised instead of returning NaN, so that an integrator or an FMU can report *what* went
    wrong (the quantity and its value) rather than producing garbage silently.
    """


@dataclass(frozen=True)
class UncertainParameter:
    """One row of the paper's Table 1 or 2: nominal value and closed interval [low, high]."""

    name: str
    nominal: float
    low: float
    high: float
    unit: str

    def __post_init__(self):
        if not self.low <= self.nominal <= self.high:
            raise ParameterError(f"{self.name}: nominal {self.nominal} outside [{self.low}, {self.high}]")


def require_positive(owner: str, **values) -> None:
    """Raise ParameterError naming the first value that is not a finite number > 0."""
    for name, value in values.items():
        ops.check(
            "finite > 0", value, ParameterError, f"{owner}: parameter {name} = {{}} must be finite and > 0", value
        )


def require_nonnegative(owner: str, **values) -> None:
    """Raise ParameterError naming the first value that is not a finite number >= 0."""
    for name, value in values.items():
        ops.check(
            "finite >= 0", value, ParameterError, f"{owner}: parameter {name} = {{}} must be finite and >= 0", value
        )
