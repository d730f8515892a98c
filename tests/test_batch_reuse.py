"""Batch runs reuse their units through fmi2Reset (cosim.batch._reusable_master): the results
must not depend on what ran before in the same process, failed runs included."""

import numpy as np
from fmpy.util import read_csv

from varload.cosim import batch
from varload.cosim.batch import RunSpec, run_batch
from varload.cosim.master import Master


def test_reused_units_give_the_fresh_answer_after_other_and_failed_runs(ssp_dir, tmp_path):
    ssp = ssp_dir / "crane_prefilter.ssp"
    slack = {"reference": {"amplitude[2]": 0.3, "omega[2]": 7.0, "phase[2]": 0.0}}
    specs = [
        RunSpec("a", {"plant": {"m": 1.4}}),
        RunSpec("heavy", {"plant": {"m": 1.6, "M": 0.6}}),
        RunSpec("slack", slack),  # fails at t = 0.49 s
        RunSpec("typo", {"plant": {"mm": 1.0}}),  # refused before it runs
        RunSpec("a_again", {"plant": {"m": 1.4}}),
    ]
    rows = {r["key"]: r for r in run_batch(ssp, specs, tmp_path, stop=2.0, step=1e-2, workers=1, progress=False)}
    assert [rows[k]["status"] for k in ("a", "heavy", "slack", "typo", "a_again")] == [
        "ok",
        "ok",
        "failed",
        "failed",
        "ok",
    ]
    assert batch._MASTERS == {}  # an in-process batch frees what it kept
    first, again = read_csv(tmp_path / "a.csv"), read_csv(tmp_path / "a_again.csv")
    with Master(ssp, {"plant": {"m": 1.4}}) as m:
        fresh = m.run(2.0, 1e-2)
    for name in fresh.dtype.names:
        assert np.array_equal(first[name], again[name]), name
        assert np.allclose(first[name], fresh[name], rtol=0, atol=1e-15), name  # CSV keeps 17 digits
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "a_again.csv").read_bytes()


def test_a_batch_process_keeps_and_reuses_its_master(ssp_dir):
    """The reuse happens (the same Master, reset, not a new one); what it saves is measured in
    benchmarks/instantiate_cost.py, not asserted here (a timing depends on the machine's load)."""
    ssp = str(ssp_dir / "scara_nominal.ssp")
    try:
        first = batch._reusable_master(ssp, {}, None)
        again = batch._reusable_master(ssp, {"plant": {"m4": 2.0}}, None)
        assert again is first and len(batch._MASTERS) == 1
    finally:
        batch.close_masters()
    assert batch._MASTERS == {}
