"""The layers: plants -> machines -> controllers -> fmus; cosim (a generic engine); study on top;
every import points down, and the engine names no plant of the paper."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ["plants", "machines", "controllers", "fmus", "cosim", "study"]
# what each package may import from the project (cosim is generic: no model, no unit code)
ALLOWED = {"plants": {"plants"}, "machines": {"plants", "machines"},
           "controllers": {"plants", "machines", "controllers"},
           "fmus": {"plants", "machines", "controllers", "fmus"}, "cosim": {"cosim"},
           "study": {"plants", "machines", "controllers", "fmus", "cosim", "study", "ssp"}}


def project_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names & set(LAYERS + ["ssp"])


@pytest.mark.parametrize("package", LAYERS)
def test_imports_point_down_the_layers(package):
    for path in sorted((ROOT / package).rglob("*.py")):
        bad = project_imports(path) - ALLOWED[package]
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_the_engine_names_no_system_of_the_paper():
    for path in sorted((ROOT / "cosim").rglob("*.py")):
        text = path.read_text().lower()
        for word in ("scara", "crane"):
            assert word not in text, f"{path.relative_to(ROOT)} names {word!r}"
