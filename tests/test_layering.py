"""The dependency rule, executable (issue 13): `controllers` and `hardware` never import
`srarm_twin`, nor each other; inside `srarm_twin` a module imports only its own layer or lower
ones (every import counts, deferred ones inside functions too). Read from the source with ast,
so a bad import fails here before anything runs it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("srarm_twin", "hardware", "controllers")
FORBIDDEN = {"controllers": {"srarm_twin", "hardware"}, "hardware": {"srarm_twin", "controllers"}}

# srarm_twin's layers, lowest first; a module not named here is an application (layer "apps")
LAYERS: list[tuple[str, set[str]]] = [
    ("base", {"params", "userinput", "scenarios", "metrics", "stopsignals"}),
    ("plant", {"chain", "model", "twin", "twin_daq"}),
    ("loop", {"loop"}),
    ("playback", {"playback"}),
    ("apps", set()),
    ("cli", {"cli", "__main__"}),
]
RANK = {name: i for i, (name, _) in enumerate(LAYERS)}


def layer_of(module: str) -> str:
    """srarm_twin.X.Y -> the layer of X."""
    top = module.split(".")[1] if module.count(".") else "__init__"
    for name, members in LAYERS:
        if top in members:
            return name
    return "apps"


def imports(path: Path, package: str) -> list[tuple[int, str]]:
    """(line, absolute module) for every import in the file, relative ones resolved."""
    module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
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


def violations() -> list[str]:
    found = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT)
            module = ".".join(rel.with_suffix("").parts)
            for line, target in imports(path, package):
                top = target.split(".")[0]
                if top in FORBIDDEN.get(package, ()):
                    found.append(f"{rel}:{line}: {package} must not import {top} (imports {target})")
                if package == "srarm_twin" and top == "srarm_twin" and target != "srarm_twin":
                    mine, theirs = layer_of(module), layer_of(target)
                    if RANK[theirs] > RANK[mine]:
                        found.append(f"{rel}:{line}: layer {mine!r} imports the higher layer {theirs!r} ({target})")
    return found


def test_the_dependency_rule_holds() -> None:
    found = violations()
    assert not found, "\n".join(found)


@pytest.mark.parametrize("module,layer", [("srarm_twin.twin", "plant"), ("srarm_twin.cli.cmd_run", "cli"),
                                          ("srarm_twin.validate.harness", "apps"), ("srarm_twin", "apps")])
def test_layers_are_found(module, layer) -> None:
    assert layer_of(module) == layer
