"""The study's build stage: the pre-filter designs, the FMUs and the SSP systems, made once
for ``varload reproduce``, ``varload robustness`` and ``varload build``.

``build/designs/<system>.json`` (the additive wiring, the SSPs' default) and
``<system>_error.json``; ``build/fmus`` (pythonfmu) and ``build/native`` (generated C);
``build/ssp/*.ssp`` and ``build/error/ssp/*.ssp`` (the pre-filter loops with the error wiring's K);
a ``Variant`` (another method's K, additive wiring) ``designs/<system>_<name>.json`` and ``<name>/``.
Each stage takes the machines to build for (``{system: Machine}``, default the paper's
``MACHINES``; a machine file's replaces its system's, ``machines.file``); a design file names the
machine it was made for, and ``check_designs`` refuses one made for another.
"""

from __future__ import annotations

import functools
import json
import multiprocessing
import shutil
from dataclasses import dataclass
from pathlib import Path

from varload.cosim.ssp import pack
from varload.fmus import FMU_KINDS
from varload.machines import MACHINES, Machine, resolve
from varload.machines import file as machine_file

from .systems import SOURCE_DIR, SYSTEMS, committed, machine_systems

WIRING_ORDER = ("additive", "error")  # the default wiring's design first: its runs start while the other is made


@dataclass(frozen=True)
class Variant:
    """A design the main job makes beside the paper's: ``varload design --method METHOD [--order N]``
    in the additive wiring (the multimodel method's only one), into ``designs/<system>_<name>.json``,
    its units and systems into ``<name>/`` (only K differs from the additive build's)."""

    name: str
    method: str
    order: int | None = None
    systems: tuple | None = None  # the machines it is made for (None: every one)
    settings: tuple = ()  # (key, value) pairs of the method's Settings (design(settings=...))


# the multimodel K, and its 4-state-per-channel reduction where it keeps its claims (the SCARA's;
# the crane's loses stability at 4 per channel: docs/design.md); the crane's minimax K (opt-in, not in
# DEFAULT_METHODS: its search takes minutes), its settings those of docs/design.md's chosen row
MINIMAX_CRANE = (
    ("signals", "e0"),
    ("channels", ("xm",)),
    ("rs_max", 0.95),
    ("rounds", 6),
    ("others", "multimodel"),
    # zm's multimodel K within 2x (EFFORT_LIMIT) slackened the rope at 2 of the 50 design vertices at h = 1 ms,
    # within 1.75x it missed half on zm (0.55); 1.9x keeps the rope taut at 1 ms (docs/design.md). xm keeps
    # 2x: within 1.75x its search ended at a K whose sensitivity peak fails the transparency claim
    ("others_effort", 1.9),
)
# issue 28's low order for the crane (8 states in all: `--order 4`, minimax's two sections per channel, every
# channel tuned) on e_0 with the RS index at most 0.95; zm's 4 states do not reach the paper's 11
# (docs/design.md), the claims hold
MINIMAX_CRANE_ORDER4 = (
    ("signals", "e0"),
    ("rs_max", 0.95),
    ("rounds", 6),  # xm's search is the minimax variant's, so its K is that one's (it keeps transparency)
)
VARIANTS = (
    Variant("multimodel", "multimodel"),
    Variant("multimodel_order4", "multimodel", 4, ("scara",)),
    Variant("minimax", "minimax", None, ("crane",), MINIMAX_CRANE),
    Variant("minimax_order4", "minimax", 4, ("crane",), MINIMAX_CRANE_ORDER4),
)
METHODS = ("paper", *dict.fromkeys(v.method for v in VARIANTS))  # varload reproduce --methods
DEFAULT_METHODS = ("paper", "multimodel")  # varload reproduce's default --methods (CI's time)


def variants_for(methods) -> tuple:
    """The VARIANTS of ``methods`` (the paper's own designs are always made).

    Raises
    ------
    ValueError : a method none of METHODS names
    """
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise ValueError(f"--methods {','.join(unknown)}: expected some of {','.join(METHODS)}")
    return tuple(v for v in VARIANTS if v.method in methods)


def default_variants() -> tuple:
    """The VARIANTS of ``DEFAULT_METHODS`` (the default main job's)."""
    return variants_for(DEFAULT_METHODS)


def design_into(system: str | Machine, wiring: str, method: str, files, settings: tuple = ()) -> list[dict]:
    """Design K for ``system`` (a name or a Machine), ``wiring`` and ``method`` (with ``settings``,
    (key, value) pairs) at each (order, path) of ``files`` (order None: full) into its file; return
    each design's checks (module-level: it runs in the main job's worker processes). A method's
    search runs once: the designs after the first re-make its choice (``design(tuned=...)``) and
    only reduce K."""
    from varload.controllers.prefilter.design import design  # python-control's imports are slow: not in every process

    out, tuned = [], None
    for order, path in files:
        d = design(system, wiring=wiring, method=method, order=order, tuned=tuned, settings=dict(settings) or None)
        d.save(path)
        out.append(d.checks)
        tuned = d.checks.get("method")
    return out


def pack_systems(units: Path, ssp_dir: Path, select=lambda spec: True, machines: dict | None = None) -> list[Path]:
    """Pack each system of ``machines`` (default ``MACHINES``: ``study.systems.SYSTEMS``) that
    ``select`` takes, with the FMUs in ``units``, into ``ssp_dir/<system>.ssp``; the paths
    written. The paper's systems come from the committed ``ssp/``, a machine file's from memory."""
    specs = (
        SYSTEMS.values() if machines is None else [s for m in machines.values() for s in machine_systems(m).values()]
    )
    return [
        pack(spec, units, ssp_dir, sources=SOURCE_DIR if committed(spec) else None) for spec in specs if select(spec)
    ]


def design_machine(path: Path) -> str | None:
    """The fingerprint (``machines.file.fingerprint``) of the machine a design file was made for;
    None for a design that names none (made by hand, or before designs named their machine)."""
    recorded = json.loads(Path(path).read_text()).get("machine")
    return recorded.get("fingerprint") if isinstance(recorded, dict) else None


def _which(path: str | None, system: str) -> str:
    return path if path else f"the paper's {system}"


def check_designs(designs, machines: dict) -> None:
    """Refuse a design file made for another machine than the one built for its system.

    Raises
    ------
    ValueError : a design whose machine (its values) differs from ``machines[its system]``
    """
    wrong = []
    for path in designs:
        data = json.loads(Path(path).read_text())
        system, machine = data.get("system"), machines.get(data.get("system"))
        made_for = design_machine(path)
        if machine is None or made_for is None or made_for == machine_file.fingerprint(machine):
            continue
        ours = machine.file.path if machine.file else None
        wrong.append(
            f"{path} was designed for {_which((data['machine'].get('file') or {}).get('path'), system)}, not for "
            f"{_which(ours, system)}: design it again (varload design {system}{f' --machine {ours}' if ours else ''})"
        )
    if wrong:
        raise ValueError("\n".join(wrong))


def prepare_build(
    build: Path, fmus: str = "native", ready=None, pool=None, machines: dict | None = None, variants=()
) -> tuple[dict, dict]:
    """Design K for each system and wiring, build the FMUs and pack the SSPs under ``build``.

    Returns ({(system, wiring or variant name): design checks}, {wiring, variant name or None:
    folder of its .ssp files}); the additive (default) design is ``designs/<system>.json`` and its
    systems ``ssp/``, the error wiring's ``designs/<system>_error.json`` and ``error/ssp/``, a
    ``Variant``'s ``designs/<system>_<name>.json`` and ``<name>/ssp/``. ``fmus`` ("native" or
    "python") is the kind of unit the SSPs hold (the pythonfmu units are built either way: the
    native ones are generated from them). ``ready(key, ssp_dirs)``, if given, is called as soon as
    the systems of a wiring or variant are packed: None (without K) before any design, then
    "additive", "error" and each variant's name (the main job starts their runs while the next
    design is made). ``pool``: a ``cosim.batch.worker_pool`` that makes the designs while the units
    without K are built. ``machines``: {system: Machine} to build for (default ``MACHINES``; only
    these are designed, built and packed). ``variants``: the ``Variant`` designs to make too.
    """
    machines = MACHINES if machines is None else {name: resolve(m) for name, m in machines.items()}
    if fmus not in FMU_KINDS:
        raise ValueError(f"fmus = {fmus!r}: expected one of {FMU_KINDS}")
    from varload.fmus.build import build_all

    designs, ssp_dirs = {}, {None: build / "ssp", "additive": build / "ssp", "error": build / "error" / "ssp"}
    # (system, key) -> (design file, wiring, method, order, settings); the additive wiring keeps <system>.json
    jobs = {
        (system, wiring): (
            build / "designs" / (f"{system}.json" if wiring == "additive" else f"{system}_{wiring}.json"),
            wiring,
            "paper",
            None,
            (),
        )
        for wiring in WIRING_ORDER
        for system in machines
    }
    for v in variants:
        ssp_dirs[v.name] = build / v.name / "ssp"
        jobs |= {
            (system, v.name): (build / "designs" / f"{system}_{v.name}.json", "additive", v.method, v.order, v.settings)
            for system in machines
            if v.systems is None or system in v.systems
        }
    # one task per system, wiring, method and settings (a method's orders share its search, the full order
    # first), in the pool while the units without K are built here, or one by one below
    tasks = {}  # (system, wiring, method, settings), the paper's (system, wiring) -> [(key, order, path)]
    for key, (path, wiring, method, order, chosen) in sorted(jobs.items(), key=lambda kv: kv[1][3] is not None):
        task = (key[0], wiring, method, chosen) if method != "paper" else key
        tasks.setdefault(task, []).append((key, order, path))
    designed = {}
    for members in tasks.values():
        (system, _), (_, wiring, method, _, chosen) = members[0][0], jobs[members[0][0]]
        files = [(o, p) for _, o, p in members]
        made = later(pool, design_into, machines[system], wiring, method, files, chosen)
        made = functools.cache(made) if pool is None else made  # without a pool: made once, when first asked
        designed |= {key: functools.partial(_nth, made, i) for i, (key, _, _) in enumerate(members)}
    native = build / "native" if fmus == "native" else None
    build_all(build / "fmus", [], native_dir=native, machines=machines)  # every unit but K
    pack_systems(native or build / "fmus", ssp_dirs[None], lambda spec: not spec.name.endswith("_prefilter"), machines)
    if ready is not None:
        ready(None, ssp_dirs)
    for key in (*WIRING_ORDER, *(v.name for v in variants)):
        ours = {system: machine for system, machine in machines.items() if (system, key) in jobs}
        designs |= {(system, key): designed[system, key]() for system in ours}
        root = build if key == "additive" else build / key
        native = root / "native" if fmus == "native" else None
        if key != "additive":  # only K differs: the other units are the additive build's
            for kind in ("fmus", "native") if native else ("fmus",):
                (root / kind).mkdir(parents=True, exist_ok=True)
                for fmu in (build / kind).glob("*.fmu"):
                    if not fmu.stem.endswith("PreFilter"):
                        shutil.copy2(fmu, root / kind / fmu.name)
        build_all(root / "fmus", [jobs[s, key][0] for s in ours], native_dir=native, prefilters_only=True)
        # a variant's folder gets the systems without K too: `varload robustness --build build/<variant>` maps it
        with_k = (lambda spec: spec.name.endswith("_prefilter")) if key in WIRING_ORDER else (lambda spec: True)
        pack_systems(native or root / "fmus", ssp_dirs[key], with_k, ours)
        if ready is not None:
            ready(key, ssp_dirs)
    return designs, ssp_dirs


def _nth(get, i: int):
    """The ``i``-th of the list ``get()`` returns (one design task's checks per order)."""
    return get()[i]


LATER_TIMEOUT = 900.0  # s: a job in the pool (the continuous check, figures) that gives no result by then failed


def later(pool, fn, *args):
    """``fn(*args)`` in ``pool`` now, or here when asked (no pool): a callable that returns the value."""
    if pool is None:
        return functools.partial(fn, *args)
    pending = pool.apply_async(fn, args)

    def get():
        try:
            return pending.get(LATER_TIMEOUT)
        except multiprocessing.TimeoutError:
            raise RuntimeError(
                f"{fn.__name__} gave no result in {LATER_TIMEOUT:g} s (did its worker process die?)"
            ) from None

    return get
