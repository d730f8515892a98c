"""cosim.results: fmpy's CSV format written and read at numpy speed -- byte for byte what fmpy
writes, the same array fmpy reads -- and the sampling of saved results."""

import numpy as np
import pytest
from fmpy.util import read_csv as fmpy_read_csv
from fmpy.util import write_csv as fmpy_write_csv
from hypothesis import given, settings
from hypothesis import strategies as st

from varload.cosim.results import decimate, read_csv, samples_every, write_csv

NAMES = ["time", "plant.q[1]", "feedback.F", "reference.y[2]"]


def result(values):
    out = np.empty(len(values), dtype=[(n, float) for n in NAMES])
    for i, n in enumerate(NAMES):
        out[n] = [row[i] for row in values]
    return out


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(floats, floats, floats, floats), min_size=1, max_size=30))
def test_bytes_equal_fmpys_writer_and_values_round_trip(tmp_path_factory, rows):
    folder = tmp_path_factory.mktemp("csv")
    r = result(rows)
    ours, theirs = write_csv(folder / "ours.csv", r), folder / "fmpy.csv"
    fmpy_write_csv(theirs, r)
    assert ours.read_bytes() == theirs.read_bytes()
    back = read_csv(ours)
    assert back.dtype.names == tuple(NAMES)
    for n in NAMES:  # every double exactly, NaN where NaN, signed zeros kept
        assert np.array_equal(back[n], r[n], equal_nan=True), n
        real = ~np.isnan(r[n])  # a NaN's sign is not kept ("nan" in both writers)
        assert np.array_equal(np.signbit(back[n][real]), np.signbit(r[n][real])), n
    assert not list(folder.glob("*.tmp"))  # written under a temporary name, then renamed


def test_reads_what_fmpy_reads(tmp_path):
    t = np.linspace(0.0, 1.0, 1001)
    r = result(np.column_stack([t, np.sin(7 * t), np.exp(t) * 1e6, -t / 3]).tolist())
    fmpy_write_csv(tmp_path / "r.csv", r)
    ours, theirs = read_csv(tmp_path / "r.csv"), fmpy_read_csv(tmp_path / "r.csv")
    assert ours.dtype.names == theirs.dtype.names
    for n in NAMES:
        assert np.array_equal(ours[n], theirs[n]), n


def test_bad_files_name_themselves(tmp_path):
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(ValueError, match="empty.csv: empty file"):
        read_csv(tmp_path / "empty.csv")
    (tmp_path / "ragged.csv").write_text('"time","y"\n0.0,1.0\n0.1\n')
    with pytest.raises(ValueError, match="ragged.csv"):
        read_csv(tmp_path / "ragged.csv")
    (tmp_path / "wide.csv").write_text('"time","y"\n0.0,1.0,2.0\n')
    with pytest.raises(ValueError, match="wide.csv: 3 columns, the header names 2"):
        read_csv(tmp_path / "wide.csv")
    (tmp_path / "header_only.csv").write_text('"time","y"\n')
    assert len(read_csv(tmp_path / "header_only.csv")) == 0


def test_decimate_keeps_every_kth_sample_and_the_last():
    r = result([[k * 0.1, k, 0.0, 0.0] for k in range(11)])
    assert decimate(r, 5)["plant.q[1]"].tolist() == [0, 5, 10]
    assert decimate(r, 4)["plant.q[1]"].tolist() == [0, 4, 8, 10]  # the end of the run is kept
    assert decimate(r, 1) is r and len(decimate(r[:0], 3)) == 0
    with pytest.raises(ValueError, match="every = 0"):
        decimate(r, 0)


def test_samples_every_wants_a_multiple_of_the_step():
    assert samples_every(1e-3, 1e-2) == 10 and samples_every(0.005, 0.005) == 1 and samples_every(1e-2, None) == 1
    for bad in (1.5e-3, 5e-4, 0.0, -1e-2):
        with pytest.raises(ValueError, match="not a positive multiple of the step"):
            samples_every(1e-3, bad)
