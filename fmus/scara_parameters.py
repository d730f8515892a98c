"""The SCARA's physical parameters as FMU variables, shared by the ScaraPlant and ScaraFeedback
units (the feedback declares the same names for its nominal p0)."""

from varload.fmus.bounds import NONNEGATIVE, POSITIVE
from varload.fmus.si_units import joint_unit
from varload.plants import scara
from varload.plants.scara import ScaraParams

JOINTS = range(1, scara.N_JOINTS + 1)
UNCERTAIN = {u.name for u in scara.UNCERTAIN}
SCALARS = [
    ("m1", "kg", "mass of link 1"),
    ("m2", "kg", "mass of link 2"),
    ("m3", "kg", "mass of the vertical slide"),
    ("m4", "kg", "mass of the end disc with payload"),
    ("l1", "m", "length of link 1"),
    ("l2", "m", "length of link 2"),
    ("r", "m", "radius of the end disc"),
]
FV_UNITS = [joint_unit(i, "N.m.s/rad", "N.s/m") for i in JOINTS]
Q_UNITS = [joint_unit(i, "rad", "m") for i in JOINTS]
QD_UNITS = [joint_unit(i, "rad/s", "m/s") for i in JOINTS]


def declare_scara_parameters(slave, tunable_uncertain: bool, p: ScaraParams | None = None) -> None:
    """The physical parameters of eqs 13-18 (shared by the plant and its feedback): masses and
    lengths > 0, frictions and g >= 0 (as ``ScaraParams.validate``); start values ``p`` (default
    Table 1's)."""
    p = ScaraParams() if p is None else p
    for name, unit, text in SCALARS:
        slave.parameter(
            name, getattr(p, name), unit, text, tunable=tunable_uncertain and name in UNCERTAIN, bound=POSITIVE
        )
    slave.parameter_vector(
        "Fv", p.Fv, FV_UNITS, "viscous friction coefficient of joint", tunable=tunable_uncertain, bound=NONNEGATIVE
    )
    slave.parameter("g", p.g, "m/s2", "gravitational acceleration", bound=NONNEGATIVE)


def scara_params(slave) -> ScaraParams:
    fv = slave.Fv
    return ScaraParams(
        m1=slave.m1,
        m2=slave.m2,
        m3=slave.m3,
        m4=slave.m4,
        l1=slave.l1,
        l2=slave.l2,
        r=slave.r,
        Fv1=fv[0],
        Fv2=fv[1],
        Fv3=fv[2],
        Fv4=fv[3],
        g=slave.g,
    )
