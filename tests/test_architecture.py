"""The package's import graph: no circles, no arrow from a lower layer to a higher one.

The layer order is written down once, here (CONTRIBUTING.md points to it). Bottom first; a module
may import from its own layer and from layers below it, never from a layer above. Every import
counts, at module level or inside a function (a deferred import is still a dependency), except
under ``if TYPE_CHECKING:``. ``quadsmc_gym/__init__.py`` is the package's face (it registers the
envs and exports ``rollout``) and may import anything.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "quadsmc_gym"

LAYERS: tuple[tuple[str, ...], ...] = (
    # the ground floor: contracts, numbers and conventions every layer shares
    ("quadsmc_gym._io", "quadsmc_gym._pool", "quadsmc_gym._threads", "quadsmc_gym._version",
     "quadsmc_gym.jit", "quadsmc_gym.contracts", "quadsmc_gym.vehicle", "quadsmc_gym.frames",
     "quadsmc_gym.mjcf_names", "quadsmc_gym.assets", "quadsmc_gym.random_streams",
     "quadsmc_gym.validation"),
    ("quadsmc_gym.trajectories", "quadsmc_gym.metrics"),
    ("quadsmc_gym.world",),           # wind, payload, sensors, chamber, scenarios
    ("quadsmc_gym.plant",),           # the physics (MuJoCo scene, analytic model)
    ("quadsmc_gym.control",),         # SMC + DOB, PID, mixers, gains
    ("quadsmc_gym.task",),            # crash rule, reward, observation bounds
    ("quadsmc_gym.closed_loop",),     # the one closed-loop driver
    ("quadsmc_gym.envs",),            # Gymnasium envs
    ("quadsmc_gym.flightlog",),       # rollout -> FlightLog
    ("quadsmc_gym.tune",),            # gain search: the science
    ("quadsmc_gym.warmup",),          # compile every kernel once, announced
    ("quadsmc_gym.jobs",),            # sweeps, the tune/sweep CLI: the job machinery
    ("quadsmc_gym.paper",),           # the paper's experiments and reports
    ("quadsmc_gym.cli", "quadsmc_gym.__main__"),
)
FACE = "quadsmc_gym"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, module: str) -> set[str]:
    """The quadsmc_gym modules ``module`` imports (absolute names), TYPE_CHECKING excluded."""
    tree = ast.parse(path.read_text(), str(path))
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for b in node.body for n in ast.walk(b))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith(FACE))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            if not name.startswith(FACE):
                continue
            # "from quadsmc_gym.world import sensors": the submodule is the dependency
            for a in node.names:
                sub = f"{name}.{a.name}"
                where = PACKAGE.parent / Path(*sub.split("."))
                if where.with_suffix(".py").exists() or (where / "__init__.py").exists():
                    out.add(sub)
                else:
                    out.add(name)
    return out - {module}


def _graph() -> dict[str, set[str]]:
    return {_module_name(p): _imports(p, _module_name(p)) for p in PACKAGE.rglob("*.py")}


def _layer(module: str) -> int | None:
    for i, names in enumerate(LAYERS):
        for n in names:
            if module == n or module.startswith(n + "."):
                return i
    return None


def test_every_module_has_a_layer():
    missing = sorted(m for m in _graph() if m != FACE and _layer(m) is None)
    assert not missing, f"modules without a layer in LAYERS: {missing}"


def test_no_import_runs_from_a_lower_layer_to_a_higher_one():
    upward = []
    for mod, deps in _graph().items():
        if mod == FACE:
            continue
        lo = _layer(mod)
        for d in sorted(deps):
            hi = _layer(d)
            if d != FACE and hi is not None and lo is not None and hi > lo:
                upward.append(f"{mod} (layer {lo}) -> {d} (layer {hi})")
            if d == FACE:
                upward.append(f"{mod} -> {FACE} (the package face)")
    assert not upward, "imports that run upward:\n" + "\n".join(upward)


def test_no_import_circles():
    graph = _graph()
    known = set(graph)

    def deps(m: str) -> set[str]:
        # a package import depends on its __init__ only; map names to modules that exist
        return {d for d in graph.get(m, ()) if d in known and d != FACE}

    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    circles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:   # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in deps(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))

    for m in sorted(known):
        if m not in index:
            visit(m)
    assert not circles, f"import circles: {circles}"


@pytest.mark.parametrize("module", ["quadsmc_gym.world.wind", "quadsmc_gym.plant.base",
                                    "quadsmc_gym.control.base"])
def test_base_modules_do_not_import_their_subclasses_or_siblings_above(module):
    """A base module imports nothing of its own package (its subclasses build on it)."""
    graph = _graph()
    pkg = module.rpartition(".")[0]
    inside = sorted(d for d in graph[module] if d.startswith(pkg + ".") and d != module)
    assert not inside, f"{module} imports {inside}"


def test_contributing_lists_the_layers_as_written_here():
    """CONTRIBUTING.md's layer table repeats LAYERS for readers: every module of LAYERS appears
    in it, in a row of its own layer, and the rows run bottom first."""
    text = (PACKAGE.parent / "CONTRIBUTING.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| ") and "`" in line
            and not line.startswith("| layer")]
    short = {n.removeprefix("quadsmc_gym."): i for i, names in enumerate(LAYERS) for n in names}
    seen: dict[str, int] = {}
    last = -1
    for row in rows:
        cells = row.split("|")
        if len(cells) < 4:
            continue
        names = [n.strip("`/ ") for n in cells[2].split(",")]
        layers = {short[n] for n in names if n in short}
        if not layers:
            continue
        assert len(layers) == 1, f"one CONTRIBUTING row spans several layers: {row}"
        (layer,) = layers
        assert layer > last, f"CONTRIBUTING's rows are not bottom first at: {row}"
        last = layer
        seen.update(dict.fromkeys(names, layer))
    missing = sorted(set(short) - set(seen))
    assert not missing, f"modules of LAYERS missing from CONTRIBUTING.md: {missing}"
