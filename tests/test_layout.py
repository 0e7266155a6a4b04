"""The package's import graph: no circle, and no import from a lower layer to a higher one.

Layers, lowest first (a module may import its own layer and the ones below, at module level
or inside a function):

0. glue with no robosmc imports: ``_jit``, ``_vmath``, ``_version``, ``_io``, ``errors``,
   ``progress``, ``tables``, ``robots.base``
1. the maths and the robots: ``rng``, ``references``, ``disturbances``, ``metrics``,
   ``control``, ``robots``
2. ``config`` (scenarios: data only, never a robot loaded)
3. ``sim.loop``, ``sim.stages``, ``sim.result``
4. ``sim.kernel_io``, ``sim.lanes`` (the loop's inputs, the SIMD kernel)
    ("sim.drive", "sim.batch", "sim.doors", "sim.control_step"),
    ("sim.simulate", "sim", "sim.mujoco_loop"),
    ("controller",),
    ("plots", "animate", "bench_numpy"),
    ("studies",),
    ("experiments", "bench"),
10. ``cli``
11. the package root ``robosmc`` (the public names), imported by nothing inside the package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

LAYERS = [
    (
        *("_jit", "_vmath", "_version", "_io", "outdir", "errors", "limits"),
        *("progress", "tables", "robots.base"),
    ),
    ("rng", "references", "disturbances", "metrics", "control", "robots"),
    ("config",),
    ("sim.loop", "sim.stages", "sim.result"),
    ("sim.kernel_io", "sim.lanes"),
    ("sim.drive", "sim.batch", "sim.doors", "sim.control_step"),
    ("sim.simulate", "sim", "sim.mujoco_loop"),
    ("controller",),
    ("plots", "animate", "bench_numpy"),
    ("studies",),
    ("experiments", "bench"),
    ("cli",),
]


def _modules() -> dict[str, Path]:
    out = {}
    for path in (SRC / "robosmc").rglob("*.py"):
        parts = path.relative_to(SRC).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def layer(module: str) -> int:
    """The layer of ``robosmc.x.y``: its longest listed prefix."""
    if module == "robosmc":
        return len(LAYERS)
    name = module.removeprefix("robosmc.")
    best, rank = "", None
    for i, names in enumerate(LAYERS):
        for prefix in names:
            if (name == prefix or name.startswith(prefix + ".")) and len(prefix) > len(best):
                best, rank = prefix, i
    assert rank is not None, f"{module} is in no layer: add it to LAYERS"
    return rank


def imports(module: str) -> set[str]:
    """The robosmc modules ``module`` imports anywhere in its source (lazily too)."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "robosmc"}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module.split(".")[0] != "robosmc":
                continue
            for alias in node.names:  # ``from robosmc.x import y``: y may be a module
                sub = f"{node.module}.{alias.name}"
                out.add(sub if sub in MODULES else node.module)
    out.discard(module)
    return out


def test_every_module_has_a_layer():
    for module in MODULES:
        layer(module)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_import_from_a_higher_layer(module):
    if module == "robosmc":
        return
    bad = sorted(t for t in imports(module) if layer(t) > layer(module))
    assert not bad, f"{module} (layer {layer(module)}) imports higher layers: {bad}"


def test_no_circle_among_module_level_imports():
    graph = {}
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        deps = set()
        for node in tree.body:  # module level only: lazy imports cannot form a circle
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for alias in node.names:
                    sub = f"{node.module}.{alias.name}"
                    deps.add(sub if sub in MODULES else node.module)
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names}
        graph[module] = {d for d in deps if d in MODULES and d != module}
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = [*stack[stack.index(nxt) :], nxt] if nxt in stack else [node, nxt]
                raise AssertionError(f"import circle: {' -> '.join(cycle)}")
            if nxt not in state:
                visit(nxt, [*stack, nxt])
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
