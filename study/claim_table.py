"""Which claims the main job makes, of which designs' runs: ``claim_rows`` joins each design's
checks and each study's per-vertex data into the claims table's rows (``study.claims`` holds
each claim's limit). Pure over plain data: ``tests/test_claims_logic.py`` crafts its inputs."""

from __future__ import annotations

from varload.machines import MACHINES

from . import claims

LONG_HORIZON = 60.0  # s: the nominal runs of a step reference that show K leaves no offset of its own


def claim_rows(
    designs: dict, data: dict, horizons: dict, machines=MACHINES, variants=(), transparency=None
) -> tuple[list[dict], list[dict], list[dict]]:
    """(the paper's claims, the information rows on K's own share, the information rows on the
    designs' robust performance) from the designs' checks, the studies' data and ``transparency``
    ({label: claims.nominal_distances}, label the system for its additive design, else
    ``<system>_<variant>``; a design without it fails its transparency rows); each variant's K
    (``build.Variant``) gets every claim of the additive design, its rows named by the variant."""
    transparency = transparency or {}
    rows, robust = [], []
    for system, machine in machines.items():
        ours = [v.name for v in variants if (system, v.name) in designs]
        for key in ("additive", "error", *ours):
            rows += claims.design_rows(system, key, designs[system, key])
            robust += claims.performance_rows(system, key, designs[system, key])
        if machine.steps:  # a step reference: K leaves no offset of its own
            for key in ("additive", "error", *ours):
                for label in (f"{system}_{key}", f"{system}_{key}_60s"):
                    h = LONG_HORIZON if label.endswith("60s") else horizons[system]
                    if label in data and h >= machine.stop_time:  # the claim is about the full horizon and 60 s
                        rows += claims.offset_rows(system, label, data[label], h)
        for key in ("additive", *ours):
            named = "" if key == "additive" else f", {key} design"  # the paper design's rows keep their names
            label = system if key == "additive" else f"{system}_{key}"
            rows += _named(claims.transparency_rows(system, transparency.get(label, {})), named)
            rows += _named(
                claims.check(system, data[f"{system}_nominal"], data[f"{system}_{key}"], where="design grid"), named
            )
            if f"{system}_unseen_{key}" in data:
                rows += _named(
                    claims.check(
                        system,
                        data[f"{system}_unseen_nominal"],
                        data[f"{system}_unseen_{key}"],
                        where="unseen vertices",
                    ),
                    named,
                )
    info = []  # K's own share: the same M-filtered reference and wiring, K disabled
    for system in machines:
        if f"{system}_additive_noK" in data:
            info += claims.check(
                system,
                data[f"{system}_additive_noK"],
                data[f"{system}_additive"],
                where="K alone: vs r = M y_r with K disabled (information)",
            )
    return rows, info, robust


def _named(rows: list[dict], suffix: str) -> list[dict]:
    """``rows`` with ``suffix`` on their "where" (which design's K the claim is about)."""
    return [r | {"where": r["where"] + suffix} for r in rows]
