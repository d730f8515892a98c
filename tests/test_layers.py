"""The layers: plants -> machines -> controllers -> fmus; cosim (a generic engine); study on top;
every import points down, and the engine names no plant of the paper."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ["plants", "machines", "controllers", "fmus", "cosim", "study"]
# what each package may import from the project (cosim is generic: no model, no unit code)
ALLOWED = {
    "plants": {"plants"},
    "machines": {"plants", "machines"},
    "controllers": {"plants", "machines", "controllers"},
    "fmus": {"plants", "machines", "controllers", "fmus"},
    "cosim": {"cosim"},
    "study": {"plants", "machines", "controllers", "fmus", "cosim", "study", "ssp"},
}


def _local(module: str) -> str:
    """A module's name inside the namespace: varload.plants.scara -> plants.scara, varload -> ''."""
    return "" if module == "varload" else module.removeprefix("varload.")


def _imported(node) -> list[str]:
    """The project modules (as ``plants.scara``) one absolute import statement names."""
    if isinstance(node, ast.Import):
        return [_local(a.name) for a in node.names if a.name.startswith("varload.")]
    if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and node.module.split(".")[0] == "varload":
        base = _local(node.module)
        return [f"{base}.{a.name}" if base else a.name for a in node.names]
    return []


def project_imports(path: Path) -> set[str]:
    names = {m.split(".")[0] for node in ast.walk(ast.parse(path.read_text())) for m in _imported(node)}
    return names & set(LAYERS + ["ssp"])


def test_every_project_import_goes_through_the_varload_namespace():
    """An import of plants, study, ... at the top level would load a second copy of a module
    (and fails once installed: the wheel has varload.* only)."""
    bare = []
    for path in sorted(ROOT.rglob("*.py")):
        if {".venv", "generated", "build", "out"} & set(path.relative_to(ROOT).parts):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else ([node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module else [])
            )
            bare += [f"{path.relative_to(ROOT)}: {n}" for n in names if n.split(".")[0] in LAYERS + ["ssp"]]
    assert not bare, bare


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


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Project module -> the project modules it imports anywhere in its text (module level or
    inside a function: a local import only hides a circle until the function runs)."""
    paths = {_module_name(p): p for pkg in LAYERS + ["ssp"] for p in (ROOT / pkg).rglob("*.py")}
    graph = {}
    for name, path in paths.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = node.module or ""
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in paths else base for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "varload":
                base = _local(node.module)
                targets = [m if m in paths else base for m in _imported(node)]
            elif isinstance(node, ast.Import):
                targets = _imported(node)
            else:
                continue
            edges |= {t for t in targets if t in paths and t != name}
        graph[name] = edges
    return graph


def test_no_import_circle_anywhere():
    graph, state, circles = import_graph(), {}, []

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                circles.append(stack[stack.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)


def test_the_circle_check_sees_a_local_import(tmp_path, monkeypatch):
    """The check itself: a local import that closes a circle is found."""
    for name, text in {
        "a.py": "import os\ndef f():\n    from varload.plants import b\n",
        "b.py": "from . import a\n",
        "__init__.py": "",
    }.items():
        (tmp_path / "plants" / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "plants" / name).write_text(text)
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path, raising=False)
    graph = import_graph()
    assert "plants.b" in graph["plants.a"] and "plants.a" in graph["plants.b"]
