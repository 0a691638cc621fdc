"""Issue 16: data flows one way. Every import in the package -- function-level ones included --
points to its own layer or a lower one:

    types (trajectory, imulog, fixes, navsolution, errors, geodesy, geometry, rotations, timeutil, units,
           progress, the Rust core)
    -> io -> estimators (gnss, gins, vo) -> fusion, evaluation -> pipeline, batch, sim
    -> commands, cli, bench
"""
from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "python" / "givnav"

LAYERS = {
    0: {"trajectory", "imulog", "fixes", "navsolution", "errors", "geodesy", "geometry", "rotations", "timeutil", "units", "progress",
        "_core", "__init__"},
    1: {"io"},
    2: {"gnss", "gins", "vo"},
    3: {"fusion", "evaluation", "eval"},
    4: {"pipeline", "batch", "sim"},
    5: {"commands", "cli", "bench", "__main__"},
}
LAYER_OF = {name: k for k, names in LAYERS.items() for name in names}


def _unit(module: str) -> str:
    """givnav.gins.engine -> gins; givnav.trajectory -> trajectory."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path, module: str):
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("givnav"):
                    yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                from importlib.util import resolve_name

                package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
                target = resolve_name("." * node.level + (node.module or ""), package)
            else:
                target = node.module or ""
            if target.startswith("givnav"):
                if target == "givnav":
                    for a in node.names:
                        yield node.lineno, f"givnav.{a.name}"
                else:
                    yield node.lineno, target


def test_every_module_is_in_a_layer():
    units = {_unit(".".join(("givnav",) + p.relative_to(PKG).with_suffix("").parts)) for p in PKG.rglob("*.py")}
    assert units <= set(LAYER_OF), sorted(units - set(LAYER_OF))


def test_imports_point_down_only():
    bad = []
    for p in sorted(PKG.rglob("*.py")):
        module = ".".join(("givnav",) + p.relative_to(PKG).with_suffix("").parts)
        me = LAYER_OF[_unit(module)]
        for line, target in _imports(p, module):
            other = _unit(target)
            if other not in LAYER_OF:
                continue  # a name re-exported by givnav/__init__ (an error class, the version)
            if LAYER_OF[other] > me:
                bad.append(f"{p.relative_to(PKG)}:{line}: {module} (layer {me}) imports {target} (layer {LAYER_OF[other]})")
    assert not bad, "\n".join(bad)
