"""The one-way architecture (issue 10), checked on the source with :mod:`ast` (nothing is imported).

Data moves one way: file -> ``OfflineDataset`` -> buffer -> algorithm -> saved model / exported policy.

* ``sb3_offline`` imports no concrete environment package (``hvac_gym``), not even inside a function.
* ``hvac_gym``'s simulator (params, weather, prices, calendar, physics, env and its parts) imports nothing
  from ``sb3_offline``; only the bridge ``hvac_gym.offline`` (and the baselines/evaluation that use it) may
  import both.
* No import cycles among the modules of both packages (function-level imports count too: a cycle hidden in a
  function body is still a cycle).
* Imports inside function bodies only for optional dependencies (:data:`OPTIONAL`).

Files that other work in progress still owns may break a rule for now: each such edge is listed, with why, in
:data:`KNOWN_VIOLATIONS`; the test fails when a listed edge disappears too, so the list only shrinks.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sb3_offline", "hvac_gym", "sb3_offline_lunarlander")
#: benchmark-data packages outside the library core: ``sb3_offline`` must not import them (entry points instead)
BENCHMARK_PACKAGES = ("hvac_gym", "sb3_offline_lunarlander")

#: the only part of hvac_gym that may import sb3_offline: the bridge (datasets, registry, plots, fine-tuning); every
#: other hvac_gym module is the simulator and its baselines (a prefix rule, so a new simulator module is covered)
BRIDGE_PREFIX = "hvac_gym.offline"


def _is_simulator(module: str) -> bool:
    return _top(module) == "hvac_gym" and not (module == BRIDGE_PREFIX or module.startswith(BRIDGE_PREFIX + "."))


#: top-level packages that may be imported inside a function body: optional extras (setup.cfg) whose
#: absence must not break ``import sb3_offline`` / ``import hvac_gym``
OPTIONAL = frozenset(
    {
        "minari",
        "pyarrow",
        "optuna",
        "onnx",
        "onnxruntime",
        "onnxscript",
        "pyenergyplus",
        "rl_zoo3",
        "sqlalchemy",
        "psycopg2",
        "tensorboard",
        # plotting only (a heavy import, ~0.5-1 s): kept out of ``import sb3_offline`` / ``import hvac_gym``
        "matplotlib",
        # the FQI agent's file format (hvac_gym.fqi_io): importing it takes ~5 s (it indexes scikit-learn's
        # types), so only reading or writing an agent file pays it
        "skops",
    }
)

#: (importing module, imported module, kind) of known violations in files other work still owns.
#: kind: "function" (a function-level import that is not an optional dependency), "library->env"
#: (sb3_offline importing hvac_gym), "simulator->library" (the simulator importing sb3_offline).
#: Shrink this list; never grow it.
KNOWN_VIOLATIONS: set[tuple[str, str, str]] = set()  # empty: every known violation is fixed

#: By design, not a debt: ``hvac_gym/__init__.py`` resolves the names of the bridge and the baselines
#: (``generate_dataset``, ``evaluate_year``, ``FQIController``, ...) in a module ``__getattr__`` (PEP 562), so
#: that ``import hvac_gym`` (the simulator, registering ``HVACSupermarket-v0``) imports neither sb3_offline
#: nor scikit-learn, while ``from hvac_gym import generate_dataset`` keeps working.
LAZY_BRIDGE_EXPORTS: set[tuple[str, str, str]] = {
    ("hvac_gym", "hvac_gym.controllers", "function"),
    ("hvac_gym", "hvac_gym.offline.datasets", "function"),
    ("hvac_gym", "hvac_gym.evaluation", "function"),
    ("hvac_gym", "hvac_gym.offline.plots", "function"),
}


@dataclass(frozen=True)
class Edge:
    """One import statement's target.

    :param src: the importing module
    :param dst: the imported module (a submodule when ``from pkg import submodule``)
    :param line: line number in ``src``
    :param function: the import is inside a function body
    """

    src: str
    dst: str
    line: int
    function: bool


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _sources() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST, type_checking: bool = False) -> list[tuple[ast.Import | ast.ImportFrom, bool]]:
    """Every import statement executed at run time (and, with ``type_checking``, those under ``if TYPE_CHECKING:``
    too), with whether it is inside a function body."""
    found: list[tuple[ast.Import | ast.ImportFrom, bool]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child) and not type_checking:
                for sub in child.orelse:
                    visit(sub, in_function)
                continue
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                found.append((child, in_function))
            visit(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    visit(tree, False)
    return found


def build_graph(type_checking: bool = False) -> tuple[set[str], list[Edge]]:
    """The modules of :data:`PACKAGES` and every import edge out of them (to any module); ``type_checking``: also
    the imports under ``if TYPE_CHECKING:``."""
    sources = _sources()
    modules = set(sources)
    edges: list[Edge] = []
    for mod, path in sources.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node, in_function in _imports(ast.parse(path.read_text(), str(path)), type_checking):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base_name = ".".join(base + ([node.module] if node.module else []))
                else:
                    base_name = node.module or ""
                targets = []
                for alias in node.names:
                    sub = f"{base_name}.{alias.name}"
                    targets.append(sub if sub in modules else base_name)
            for dst in dict.fromkeys(targets):
                edges.append(Edge(mod, dst, node.lineno, in_function))
    return modules, edges


def _top(name: str) -> str:
    return name.partition(".")[0]


def _violations() -> set[tuple[str, str, str]]:
    modules, edges = build_graph()
    found = set()
    for e in edges:
        if e.function and _top(e.dst) not in OPTIONAL:
            found.add((e.src, e.dst, "function"))
        if _top(e.src) == "sb3_offline" and _top(e.dst) in BENCHMARK_PACKAGES:
            found.add((e.src, e.dst, "library->env"))
        if _is_simulator(e.src) and _top(e.dst) == "sb3_offline":
            found.add((e.src, e.dst, "simulator->library"))
    return found


def _cycles(modules: set[str], edges: list[Edge]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), each sorted."""
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for e in edges:
        if e.dst in modules and e.dst != e.src:
            graph[e.src].add(e.dst)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def strongconnect(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    return out


def test_graph_sees_relative_function_level_and_submodule_imports():
    # the parser itself: a relative submodule import, a function-level one and a TYPE_CHECKING one
    modules, edges = build_graph()
    assert "sb3_offline.datasets.core" in modules and "hvac_gym.env" in modules
    by_src = {(e.src, e.dst) for e in edges}
    assert ("hvac_gym.env", "hvac_gym.calendar") in by_src  # `from . import calendar as cal`
    assert any(e.function and _top(e.dst) == "minari" for e in edges)  # optional extras stay lazy
    assert not any(e.dst == "typing" and e.function for e in edges)


def test_one_way_rules_hold_except_known_violations():
    found = _violations()
    new = sorted(found - KNOWN_VIOLATIONS - LAZY_BRIDGE_EXPORTS)
    assert not new, "import rule broken (src, dst, kind):\n" + "\n".join(map(str, new))
    gone = sorted((KNOWN_VIOLATIONS | LAZY_BRIDGE_EXPORTS) - found)
    assert not gone, "fixed; remove from KNOWN_VIOLATIONS:\n" + "\n".join(map(str, gone))


def test_no_import_cycles():
    """Not even through a function-level import or one only a type checker follows (``if TYPE_CHECKING:``)."""
    modules, edges = build_graph(type_checking=True)
    assert _cycles(modules, edges) == []


def test_cycle_finder_finds_a_planted_cycle():
    edges = [Edge("a", "b", 1, False), Edge("b", "c", 1, True), Edge("c", "a", 1, False), Edge("c", "d", 1, False)]
    assert _cycles({"a", "b", "c", "d"}, edges) == [["a", "b", "c"]]


def test_the_bridge_prefix_is_the_only_part_of_hvac_gym_that_may_import_the_library():
    assert _is_simulator("hvac_gym") and _is_simulator("hvac_gym.env") and _is_simulator("hvac_gym.a_new_module")
    assert _is_simulator("hvac_gym.offlinex")  # a name that only starts like the bridge
    assert not _is_simulator("hvac_gym.offline") and not _is_simulator("hvac_gym.offline.datasets")
    assert not _is_simulator("sb3_offline.datasets")
