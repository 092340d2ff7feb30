"""The package's layers: no module imports a layer above its own (checked on the source, not at run time)."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jaxhybrid"

# lower number = lower layer; a module may import its own layer and every layer below it
LAYERS = {"_files": 0, "errors": 0, "_validate": 0, "primitives": 1, "kinematics": 2, "demos": 3, "methods": 3,
          "app": 4, "data": 0, "configs": 0, "paper": 5, "cli": 6, "__init__": 7}
SIBLINGS_APART = {("demos", "methods"), ("methods", "demos")}  # one layer, but neither imports the other


def _room(module: str) -> str:
    return module.split(".")[1] if module.count(".") else "__init__"


def _imports(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("jaxhybrid"):
            if node.module == "jaxhybrid":
                yield from (f"jaxhybrid.{a.name}" for a in node.names)
            else:
                yield node.module
                yield from (f"{node.module}.{a.name}" for a in node.names)  # a submodule, or harmless
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names if a.name.startswith("jaxhybrid."))


def test_every_module_has_a_layer():
    rooms = {p.relative_to(PACKAGE).parts[0].removesuffix(".py") for p in PACKAGE.rglob("*.py")}
    assert rooms <= set(LAYERS), f"modules outside every layer: {sorted(rooms - set(LAYERS))}"


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_import_runs_up_a_layer(path):
    own = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
    bad = []
    for target in _imports(path):
        room = _room(target)
        if room not in LAYERS:
            continue
        if LAYERS[room] > LAYERS[own] or (own, room) in SIBLINGS_APART:
            bad.append(target)
    assert not bad, f"{path.relative_to(PACKAGE)} ({own}) imports a higher or sibling layer: {bad}"


def test_generic_code_never_imports_the_paper():
    for path in PACKAGE.rglob("*.py"):
        own = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
        if own in ("paper", "cli", "__init__"):
            continue
        assert not [t for t in _imports(path) if t.startswith("jaxhybrid.paper")], path


def test_no_two_modules_import_each_other():
    """Not even through a function-level import (the paper's experiment and random-goal modules once did)."""
    graph = {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE).with_suffix("")
        name = ".".join(("jaxhybrid", *rel.parts)).removesuffix(".__init__")
        graph[name] = set(_imports(path))
    pairs = sorted({tuple(sorted((a, b))) for a, deps in graph.items() for b in deps
                    if b != a and a in graph.get(b, ()) and "__init__" not in (a, b) and b != "jaxhybrid"})
    assert not pairs, pairs
