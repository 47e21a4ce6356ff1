"""The dependency rule, executable (issue 13): `controllers` and `hardware` never import
`srarm_twin`, nor each other; inside `srarm_twin` a module imports only its own layer or lower
ones (every import counts, deferred ones inside functions too). Read from the source with ast,
so a bad import fails here before anything runs it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("srarm_twin", "hardware", "controllers", "benchmarks")
FORBIDDEN = {"controllers": {"srarm_twin", "hardware", "benchmarks"}, "hardware": {"srarm_twin", "controllers", "benchmarks"}}

# srarm_twin's layers, lowest first, by subpackage (or subpackage.module where one module of a
# subpackage sits lower than the rest); a module not named here is an application ("apps")
LAYERS: list[tuple[str, set[str]]] = [
    ("core", {"core"}),
    ("plant", {"plant"}),
    ("loop", {"experiments.loop"}),
    ("playback", {"fit.playback"}),
    ("apps", set()),
    ("cli", {"cli", "__main__"}),
]
RANK = {name: i for i, (name, _) in enumerate(LAYERS)}
#: the one place the product may reach the benchmarks: the `bench` command (and `render --benchmark`)
BENCHMARK_USERS = {"srarm_twin.cli.cmd_bench", "srarm_twin.cli.cmd_render"}


def layer_of(module: str) -> str:
    """srarm_twin.X.Y... -> the layer of X.Y, else of X."""
    parts = module.split(".")[1:] or ["__init__"]
    for key in (".".join(parts[:2]), parts[0]):
        for name, members in LAYERS:
            if key in members:
                return name
    return "apps"


def imports(path: Path, root: Path) -> list[tuple[int, str]]:
    """(line, absolute module) for every import in the file, relative ones resolved."""
    module = ".".join(path.relative_to(root).with_suffix("").parts)
    parts = module.split(".")
    if path.name == "__init__.py":
        parts = parts[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = parts[: len(parts) - node.level + (1 if path.name == "__init__.py" else 0)]
                target = ".".join(base + ([node.module] if node.module else []))
                names = [f"{target}.{a.name}" for a in node.names] if not node.module else [target]
                out += [(node.lineno, n) for n in names]
            elif node.module:
                out.append((node.lineno, node.module))
    return out


def violations(root: Path = ROOT) -> list[str]:
    found = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            rel = path.relative_to(root)
            module = ".".join(rel.with_suffix("").parts).removesuffix(".__init__")
            for line, target in imports(path, root):
                top = target.split(".")[0]
                if top in FORBIDDEN.get(package, ()):
                    found.append(f"{rel}:{line}: {package} must not import {top} (imports {target})")
                if package == "srarm_twin" and top == "benchmarks" and module not in BENCHMARK_USERS:
                    found.append(f"{rel}:{line}: the product must not import benchmarks (imports {target})")
                if package == "srarm_twin" and top == "srarm_twin" and target != "srarm_twin":
                    mine, theirs = layer_of(module), layer_of(target)
                    if RANK[theirs] > RANK[mine]:
                        found.append(f"{rel}:{line}: layer {mine!r} imports the higher layer {theirs!r} ({target})")
    return found


def test_the_dependency_rule_holds() -> None:
    found = violations()
    assert not found, "\n".join(found)


@pytest.mark.parametrize("bad", [
    ("controllers/pid_bad.py", "from srarm_twin.plant.twin import Twin\n", "controllers must not import srarm_twin"),
    ("hardware/bad.py", "import controllers\n", "hardware must not import controllers"),
    ("srarm_twin/plant/bad.py", "def f():\n    from srarm_twin.fit.compare import compare\n",
     "layer 'plant' imports the higher layer 'apps'"),
    ("srarm_twin/core/bad.py", "from ..plant import chain\n", "layer 'core' imports the higher layer 'plant'"),
    ("srarm_twin/experiments/loop.py", "from srarm_twin.logs.runlog import RunLogger\n",
     "layer 'loop' imports the higher layer 'apps'"),
    ("srarm_twin/logs/bad.py", "import benchmarks.suite\n", "the product must not import benchmarks"),
])
def test_a_deliberate_bad_import_is_caught(tmp_path, bad) -> None:
    rel, source, message = bad
    path = tmp_path / rel
    path.parent.mkdir(parents=True)
    path.write_text(source)
    found = violations(tmp_path)
    assert len(found) == 1 and message in found[0] and found[0].startswith(f"{rel}:"), found


@pytest.mark.parametrize("module,layer", [("srarm_twin.plant.twin", "plant"), ("srarm_twin.cli.cmd_run", "cli"),
                                          ("srarm_twin.experiments.loop", "loop"),
                                          ("srarm_twin.experiments.experiment", "apps"),
                                          ("srarm_twin.fit.playback", "playback"), ("srarm_twin.core.metrics", "core"),
                                          ("srarm_twin.validate.harness", "apps"), ("srarm_twin", "apps")])
def test_layers_are_found(module, layer) -> None:
    assert layer_of(module) == layer
