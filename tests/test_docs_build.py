"""The documentation: docs/ builds with Sphinx without a single warning (myst-parser pages, the
API reference from the numpydoc docstrings of every module), the README's links into docs/
resolve, and no text of the repository points at a folder outside it."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PACKAGES = ("plants", "machines", "controllers", "fmus", "cosim", "study", "ssp")


@pytest.mark.slow  # about 20 s: Sphinx imports and documents every module
def test_docs_build_without_warnings(tmp_path):
    # built from a copy, so that autosummary's generated pages stay out of the work tree
    source = tmp_path / "docs"
    shutil.copytree(DOCS, source, ignore=shutil.ignore_patterns("generated", "_build"))
    env = {**os.environ, "VARLOAD_ROOT": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(source), str(tmp_path / "html")],
        env=env,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr[-5000:]
    html = tmp_path / "html"
    for page in ("index", "design", "fmus", "performance", "cluster", "robustness", "reproduce", "testing", "api"):
        assert (html / f"{page}.html").is_file(), page
    # every module of the packages has its API page (autosummary :recursive:)
    for package in PACKAGES:
        for module in (ROOT / package).rglob("*.py"):
            parts = module.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            assert (html / "generated" / f"varload.{name}.html").is_file(), name


def test_readme_links_into_docs_resolve():
    readme = (ROOT / "README.md").read_text()
    links = re.findall(r"\]\((docs/[^)#\s]+)(?:#[^)]*)?\)", readme)
    assert links, "the README links into docs/"
    for link in links:
        assert (ROOT / link).is_file(), link


def test_no_text_points_outside_the_repository():
    """Only CI's lookup of OMSimulator knows the folder beside the clone (.ci/run, and the
    conformance tests that take it from there); users set VARLOAD_OMSIMULATOR."""
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if tracked.returncode != 0:
        pytest.skip("not a git checkout")
    allowed = {".ci/run", "tests/conformance/test_omsimulator.py", "tests/test_docs_build.py"}
    found = []
    for name in tracked.stdout.split():
        path = ROOT / name
        if name in allowed or not path.is_file() or path.suffix in (".fmu", ".png", ".zip"):
            continue
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        found += [f"{name}:{i}" for i, line in enumerate(text.splitlines(), 1) if "../shared" in line]
    assert not found, found
