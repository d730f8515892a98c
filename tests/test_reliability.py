"""Malformed and untrusted input: archives that would escape or explode, broken SSPs and
design files, and determinism of the CSVs."""

import json
import stat
import zipfile

import pytest

from varload.cosim.archive import ArchiveError, safe_extract
from varload.study.cli import main


def make_zip(path, members):
    with zipfile.ZipFile(path, "w") as zf:
        for name, data, mode in members:
            info = zipfile.ZipInfo(name)
            if mode is not None:
                info.external_attr = mode << 16
            zf.writestr(info, data)
    return path


@pytest.mark.parametrize(
    "name, mode, message",
    [
        ("../evil.txt", None, "outside the extraction folder"),
        ("a/../../evil.txt", None, "outside the extraction folder"),
        ("/tmp/evil.txt", None, "absolute path"),
        ("link", stat.S_IFLNK | 0o777, "symbolic link"),
        ("fifo", stat.S_IFIFO | 0o644, "not a regular file"),
    ],
)
def test_escaping_members_are_refused_before_anything_is_written(tmp_path, name, mode, message):
    archive = make_zip(tmp_path / "bad.ssp", [("SystemStructure.ssd", b"<x/>", None), (name, b"boom", mode)])
    dest = tmp_path / "dest"
    dest.mkdir()
    with pytest.raises(ArchiveError, match=message):
        safe_extract(archive, dest)
    assert list(dest.iterdir()) == [] and not (tmp_path / "evil.txt").exists()


def test_an_archive_that_unpacks_too_large_is_refused(tmp_path):
    archive = make_zip(tmp_path / "big.fmu", [("a", b"0" * 4096, None), ("b", b"0" * 4096, None)])
    with pytest.raises(ArchiveError, match="unpacks to more than 5000 bytes"):
        safe_extract(archive, tmp_path, max_total=5000)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: (d / "x.ssp").write_bytes(b"not a zip") and d / "x.ssp", "not a zip archive"),
        (lambda d: make_zip(d / "x.ssp", [("SystemStructure.ssd", b"<ssd:nonsense xmlns:ssd='x'/>", None)]), "x.ssp"),
        (lambda d: d / "missing.ssp", "no such file"),
    ],
)
def test_broken_ssp_is_a_one_line_error_with_exit_2(tmp_path, capsys, make, message):
    path = make(tmp_path)
    assert main(["run", str(path), "--stop", "1"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and err.count("\n") == 1


def test_design_with_wrong_shapes_is_refused(tmp_path, capsys):
    bad = tmp_path / "scara.json"
    bad.write_text(json.dumps({"system": "scara", "K": {"A": [[-1.0]], "B": [[1.0, 0.0]], "C": [[1.0]], "D": [[0.0]]}}))
    assert main(["build", "--out", str(tmp_path / "b"), "--design", str(bad), "--no-shim"]) == 2
    err = capsys.readouterr().err
    assert "scara.json" in err and "K.B has shape (1, 2), expected (1, 4)" in err


def test_the_same_run_twice_gives_byte_identical_csvs(ssp_dir, tmp_path):
    for k in (1, 2):
        assert (
            main(
                [
                    "run",
                    str(ssp_dir / "crane_prefilter.ssp"),
                    "--stop",
                    "1",
                    "--step",
                    "0.01",
                    "--no-progress",
                    "--set",
                    "plant.m=1.4",
                    "--out",
                    str(tmp_path / f"run{k}.csv"),
                ]
            )
            == 0
        )
    assert (tmp_path / "run1.csv").read_bytes() == (tmp_path / "run2.csv").read_bytes()
