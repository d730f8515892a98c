"""``varload reproduce --resume`` keeps a study's runs only when what they depend on is unchanged:
the packed systems' bytes differ with every build (generation time, GUID), so the study's runs
carry a fingerprint of the design's K, the horizon, the kind of units and the machine instead."""

import json

from varload.machines import MACHINES
from varload.study.studies import Study
from varload.study.studies import fingerprint as _fingerprint


def write_design(folder, name, A):
    (folder / f"{name}.json").write_text(json.dumps({"K": {"A": A, "B": [[1.0]], "C": [[1.0]], "D": [[0.0]]}}))


def test_a_new_K_horizon_units_or_machine_change_the_fingerprint(tmp_path):
    crane = MACHINES["crane"]
    paper = Study("crane_additive", "crane", "crane_prefilter", "additive")
    variant = Study("crane_minimax", "crane", "crane_prefilter", "additive", design="minimax")
    without = Study("crane_nominal", "crane", "crane_nominal", None)
    write_design(tmp_path, "crane", [[-1.0]])
    write_design(tmp_path, "crane_minimax", [[-1.0]])
    base = _fingerprint(paper, tmp_path, 20.0, "native", crane)
    assert _fingerprint(paper, tmp_path, 20.0, "native", crane) == base  # the same inputs: kept
    assert _fingerprint(variant, tmp_path, 20.0, "native", crane) == base  # the same K under another name
    write_design(tmp_path, "crane_minimax", [[-1.0 - 1e-15]])  # the variant's K re-made, off by 1 ulp
    assert _fingerprint(variant, tmp_path, 20.0, "native", crane) != base
    assert _fingerprint(paper, tmp_path, 8.0, "native", crane) != base  # --quick's horizon
    assert _fingerprint(paper, tmp_path, 20.0, "python", crane) != base  # the other units
    assert _fingerprint(paper, tmp_path, 20.0, "native", MACHINES["scara"]) != base
    no_K = _fingerprint(without, tmp_path / "absent", 20.0, "native", crane)  # reads no design
    disabled = Study(
        "crane_additive_noK", "crane", "crane_prefilter", "additive", extra=(("prefilter", "enabled", False),)
    )
    assert no_K != base and _fingerprint(disabled, tmp_path, 20.0, "native", crane) != base
