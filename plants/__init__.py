"""Plant models of varload as plain numpy: the SCARA arm (eqs 13-18) and the 2-D crane (eq 23).

Each module holds one plant: its parameters (a frozen dataclass with the paper's names), the
uncertain box of the paper's Table, and the dynamics as functions of state and input. No FMI, no
scipy: the FMUs in ``fmus/`` and the monolithic closed loop in ``controllers/`` call these same
functions.
"""

from .common import ParameterError, SingularityError, UncertainParameter

__all__ = ["ParameterError", "SingularityError", "UncertainParameter"]
