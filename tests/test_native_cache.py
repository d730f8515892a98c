"""The cache of native builds (fmus.native.fmi2): a repeated build is a copy, and anything the
unit depends on -- its modelDescription, its configuration, the sources that are traced or
compiled -- makes it a new build; pythonfmu's random guid and date do not."""

import re
import shutil
import xml.etree.ElementTree as ET
import zipfile

import pytest

from varload.fmus.build import build_all, unit_module
from varload.fmus.native import fmi2 as native


def guid(fmu):
    with zipfile.ZipFile(fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml")).get("guid")


def no_build(*args):
    raise AssertionError("built although the cache holds the unit")


def test_a_repeated_build_is_a_copy_with_the_same_guid(fmu_dir, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    fmu = fmu_dir / "CranePlant.fmu"
    first = native.build_native(fmu, unit_module("CranePlant"), tmp_path / "a", cache=cache)
    assert len(list(cache.glob("native/*/CranePlant.fmu"))) == 1
    monkeypatch.setattr(native, "_build", no_build)
    again = native.build_native(fmu, unit_module("CranePlant"), tmp_path / "b", cache=cache)
    assert again.read_bytes() == first.read_bytes()
    # a fresh pythonfmu build of the same unit (a new random guid and date) is the same input
    rebuilt = build_all(tmp_path / "py", [], use_shim=False)
    fresh = next(f for f in rebuilt if f.stem == "CranePlant")
    assert guid(fresh) != guid(fmu)
    third = native.build_native(fresh, unit_module("CranePlant"), tmp_path / "c", cache=cache)
    assert guid(third) == guid(first)


def rewritten(fmu, dest, config=None, description=None):
    """A copy of ``fmu`` with its unit_config.json and/or modelDescription.xml replaced."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(dest, "w") as out:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "resources/unit_config.json" and config is not None:
                data = config(data)
            if item.filename == "modelDescription.xml" and description is not None:
                data = description(data)
            out.writestr(item, data)
    return dest


def test_the_key_follows_the_configuration_and_the_description_not_the_guid(fmu_dir, tmp_path):
    fmu, module = fmu_dir / "ScaraPreFilter.fmu", unit_module("ScaraPreFilter")
    key = native.build_key(fmu, module)
    # another design: one matrix entry of K in unit_config.json, nothing else
    other = rewritten(fmu, tmp_path / "other.fmu", config=lambda b: b.replace(b"0.5", b"0.55", 1))
    # the same unit with a new guid and date (what a fresh pythonfmu build changes)
    regenerated = rewritten(
        fmu,
        tmp_path / "regenerated.fmu",
        description=lambda b: re.sub(
            rb'generationDateAndTime="[^"]*"',
            b'generationDateAndTime="2000-01-01T00:00:00Z"',
            re.sub(rb' guid="[^"]*"', b' guid="{00000000-0000-0000-0000-000000000000}"', b),
        ),
    )
    # another start value in the modelDescription
    started = rewritten(fmu, tmp_path / "started.fmu", description=lambda b: b.replace(b'start="0"', b'start="1"', 1))
    assert guid(regenerated) != guid(fmu) and b'start="1"' in zipfile.ZipFile(started).read("modelDescription.xml")
    assert native.build_key(other, module) != key and native.build_key(started, module) != key
    assert native.build_key(regenerated, module) == key
    assert native.build_key(fmu, "varload_crane_plant") != key  # another slave module: another trace


@pytest.mark.slow  # 7 s: three cold native builds
def test_another_configuration_or_no_cache_builds(fmu_dir, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    native.build_native(fmu_dir / "CraneReference.fmu", unit_module("CraneReference"), tmp_path / "a", cache=cache)
    calls = []
    real = native._build
    monkeypatch.setattr(native, "_build", lambda *a: calls.append(a[0].stem) or real(*a))
    native.build_native(fmu_dir / "ScaraReference.fmu", unit_module("ScaraReference"), tmp_path / "a", cache=cache)
    native.build_native(fmu_dir / "CraneReference.fmu", unit_module("CraneReference"), tmp_path / "b", cache=None)
    assert calls == ["ScaraReference", "CraneReference"]


def test_a_changed_source_changes_the_key(tmp_path):
    root = native.Path(native.__file__).resolve().parents[2]
    for package in native.PACKAGES:
        shutil.copytree(root / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    before = native.sources_digest(tmp_path)
    assert before == native.sources_digest(root)  # the digest is of the contents, not of where they are
    runtime = tmp_path / "fmus" / "native" / "runtime" / "varload_runtime.c"
    runtime.write_text(runtime.read_text() + "\n")
    after_runtime = native.sources_digest.__wrapped__(tmp_path)
    model = tmp_path / "plants" / "crane.py"
    model.write_text(model.read_text() + "# one more line\n")
    after_model = native.sources_digest.__wrapped__(tmp_path)
    assert len({before, after_runtime, after_model}) == 3


@pytest.mark.parametrize("value, expected", [("off", None), ("", None), ("/x/cache", "/x/cache")])
def test_the_cache_folder_comes_from_the_environment(monkeypatch, value, expected):
    monkeypatch.setenv("VARLOAD_CACHE", value)
    got = native.cache_dir()
    assert (None if got is None else str(got)) == expected


def test_the_default_cache_is_under_xdg_cache_home(monkeypatch, tmp_path):
    monkeypatch.delenv("VARLOAD_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert native.cache_dir() == tmp_path / "varload"
