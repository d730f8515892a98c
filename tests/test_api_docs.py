"""The public API is documented as python-control documents its own (numpydoc): every parameter
of these callables appears in its Parameters section, and Returns / Raises are there where the
call returns or raises; docs/api.md renders them (tests/test_docs_build.py)."""

import inspect
import re

import pytest

from varload.controllers.prefilter import mu
from varload.controllers.prefilter.design import design
from varload.cosim.batch import run_batch
from varload.cosim.master import Master
from varload.cosim.unit import Unit
from varload.fmus.base import VarloadSlave

# (object, its documentation holder, sections required besides Parameters)
API = [
    (Master.__init__, Master, ("Raises",)),
    (Master.run, Master.run, ("Returns", "Raises")),
    (Master.reset, Master.reset, ("Raises",)),
    (Unit.__init__, Unit, ("Raises",)),
    (Unit.initialize, Unit.initialize, ("Raises",)),
    (Unit.set, Unit.set, ("Raises",)),
    (Unit.get, Unit.get, ("Returns", "Raises")),
    (Unit.step, Unit.step, ("Raises",)),
    (run_batch, run_batch, ("Returns",)),
    (design, design, ("Returns", "Raises")),
    (mu.analyse, mu.analyse, ("Returns",)),
    (mu.analyse_design, mu.analyse_design, ("Returns",)),
    (mu.mu_upper_bound, mu.mu_upper_bound, ("Returns", "Raises")),
    (mu.channel_interconnection, mu.channel_interconnection, ("Returns",)),
    (mu.describe, mu.describe, ("Returns",)),
    (VarloadSlave.__init__, VarloadSlave, ()),
    (VarloadSlave.parameter, VarloadSlave.parameter, ()),
    (VarloadSlave.parameter_vector, VarloadSlave.parameter_vector, ()),
    (VarloadSlave.input_vector, VarloadSlave.input_vector, ()),
    (VarloadSlave.output_vector, VarloadSlave.output_vector, ()),
]


def sections(doc: str) -> dict[str, str]:
    """numpydoc sections: title line followed by a line of dashes."""
    parts = re.split(r"^\s*(\w[\w ]*)\n\s*-{3,}\s*$", inspect.cleandoc(doc), flags=re.M)
    return {parts[i].strip(): parts[i + 1] for i in range(1, len(parts) - 1, 2)}


def documented(section: str) -> set[str]:
    names = set()
    for line in section.splitlines():
        m = re.match(r"^(\*{0,2}[A-Za-z_][\w, *]*?)\s*(?::|$)", line)
        if m and not line.startswith((" ", "\t")):
            names |= {n.strip() for n in m.group(1).split(",")}
    return names


@pytest.mark.parametrize("func, holder, required", API, ids=lambda x: getattr(x, "__qualname__", ""))
def test_every_parameter_is_documented(func, holder, required):
    doc = sections(holder.__doc__ or "")
    assert "Parameters" in doc, f"{holder.__qualname__}: no Parameters section"
    names = documented(doc["Parameters"])
    for p in inspect.signature(func).parameters.values():
        if p.name == "self":
            continue
        label = {p.VAR_KEYWORD: f"**{p.name}", p.VAR_POSITIONAL: f"*{p.name}"}.get(p.kind, p.name)
        assert label in names, f"{func.__qualname__}: parameter {label!r} undocumented (have {sorted(names)})"
    for title in required:
        assert title in doc, f"{holder.__qualname__}: no {title} section"


def test_the_checker_catches_an_undocumented_parameter():
    def f(a, b):
        """Doc.

        Parameters
        ----------
        a : int
            The a.
        """

    assert documented(sections(f.__doc__)["Parameters"]) == {"a"}
