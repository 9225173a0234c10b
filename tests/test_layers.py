"""Layers import downwards only (README, Architecture; issue 18 item 3).

Every module under ``src/roboctrl`` is parsed (nothing is imported to find the imports):
an ``import`` statement — at module level or inside a function — a lazy-export table
(``_LAZY``) or a literal ``importlib.import_module("roboctrl. …")`` naming a module of a
higher layer fails the test, and so does an import cycle between two modules. Imports under
``if TYPE_CHECKING:`` are annotations only and are not counted. The exceptions are listed
below, each with its reason; a shim leaves the list with the deprecated names it serves.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import pathlib
import warnings

import pytest

SRC = pathlib.Path(__file__).resolve().parent.parent / "src" / "roboctrl"

#: the README's table from the bottom up; one entry is one layer (plot and report share one)
LAYERS = ("models", "trajectory", "control", "simulation", "analysis", "vision",
          "identification", ("plot", "report"), "study", "scenario", "cli")
RANK = {name: rank for rank, entry in enumerate(LAYERS)
        for name in ((entry,) if isinstance(entry, str) else entry)}
CROSS_CUTTING = -1  # roboctrl's own top-level modules (errors, _validate, _lazy, …)

#: (importing module, imported module): the deprecation shims. Each imports, inside a
#: function, the new home of names that moved up a layer — a PEP 562 ``__getattr__`` of
#: the old module, or a result's drawing method that now calls roboctrl.plot — and warns.
SHIMS = {
    ("roboctrl.control.learning", "roboctrl.analysis.learning"),  # run_iterative_learning, ILCResult
    ("roboctrl.control.tracking", "roboctrl.simulation.compare"),  # compare_laws, ComparisonTable
    ("roboctrl.analysis.force_file", "roboctrl.scenario.force"),  # analyse_force_file
    ("roboctrl.analysis.exercises", "roboctrl.scenario.exercises"),  # time_scaling_file, contact_…
    ("roboctrl.analysis.redundancy", "roboctrl.scenario.exercises"),  # redundancy_file
    ("roboctrl.study.cli", "roboctrl.scenario.sweep"),  # load_sweep, run_sweep_file
    ("roboctrl.vision.tour", "roboctrl.report.vision"),  # tour_section
    ("roboctrl.simulation.result", "roboctrl.plot.timeseries"),  # SimulationResult.plot
    ("roboctrl.analysis.learning", "roboctrl.plot.learning"),  # ILCResult.plot
    ("roboctrl.analysis.exercises", "roboctrl.plot.lyapunov"),  # LyapunovTrace.plot
    ("roboctrl.vision.ibvs", "roboctrl.plot.vision"),  # VisualServoResult.plot_*
}
#: import cycles tolerated (none: core → compiled → loop, lanes, failure)
CYCLES: set[frozenset[str]] = set()


def _modules() -> dict[str, tuple[pathlib.Path, bool]]:
    """Dotted name → (file, is a package) for every module of the source tree."""
    out = {}
    for path in sorted(SRC.rglob("*.py")):
        parts = ["roboctrl", *path.relative_to(SRC).with_suffix("").parts]
        package = parts[-1] == "__init__"
        out[".".join(parts[:-1] if package else parts)] = (path, package)
    return out


MODULES = _modules()


def _layer(module: str) -> int | None:
    """The rank of a module's layer; None for the package ``roboctrl`` itself."""
    parts = module.split(".")
    if len(parts) == 1:
        return None
    return RANK.get(parts[1], CROSS_CUTTING)


def _root_name(name: str) -> str:
    """The module behind ``from roboctrl import name`` (a submodule, or where it is defined)."""
    if f"roboctrl.{name}" in MODULES:
        return f"roboctrl.{name}"
    value = getattr(importlib.import_module("roboctrl"), name)
    return getattr(value, "__module__", "roboctrl")


def _resolve(module: str, names) -> list[str]:
    """What ``from module import names`` loads: the submodules named, else ``module``."""
    if module == "roboctrl":
        return [_root_name(n) for n in names]
    out = [f"{module}.{n}" for n in names if f"{module}.{n}" in MODULES]
    return out if len(out) == len(names) else [module, *out]


def _is_type_checking(node: ast.If) -> bool:
    return "TYPE_CHECKING" in ast.unparse(node.test)


def imports(module: str) -> list[tuple[str, int, bool]]:
    """``(imported module, line, inside a function)`` for every roboctrl import of ``module``."""
    path, package = MODULES[module]
    here = module if package else module.rpartition(".")[0]
    return imports_in(path.read_text(encoding="utf-8"), here)


def imports_in(source: str, here: str) -> list[tuple[str, int, bool]]:
    """The roboctrl imports of ``source``, a module of the package ``here``."""
    found = []

    def add(target, node, local):
        if target == "roboctrl" or target.startswith("roboctrl."):
            found.append((target, node.lineno, local))

    def visit(node, local):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                continue
            inner = local or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            if isinstance(child, ast.ImportFrom):
                base = importlib.util.resolve_name("." * child.level + (child.module or ""), here) \
                    if child.level else child.module
                for target in _resolve(base, [a.name for a in child.names]):
                    add(target, child, local)
            elif isinstance(child, ast.Import):
                for alias in child.names:
                    add(alias.name, child, local)
            elif isinstance(child, ast.Assign) and isinstance(child.value, ast.Dict) and any(
                    isinstance(t, ast.Name) and t.id == "_LAZY" for t in child.targets):
                for value in child.value.values:  # a lazy-export table: name → relative module
                    add(importlib.util.resolve_name(value.value, here), value, local)
            elif (isinstance(child, ast.Call) and isinstance(child.func, ast.Attribute)
                  and child.func.attr == "import_module" and child.args):
                arg = child.args[0]
                head = arg.values[0] if isinstance(arg, ast.JoinedStr) and arg.values else arg
                if isinstance(head, ast.Constant) and isinstance(head.value, str):
                    text = head.value if arg is head else head.value.rstrip(".")
                    add(text, child, local)
            visit(child, inner)

    visit(ast.parse(source), False)
    return found


EDGES = {module: imports(module) for module in MODULES}


def _upward(module: str) -> list[str]:
    rank = _layer(module)
    if rank is None:  # the package roboctrl: its subpackages load on first access
        return []
    out = []
    for target, line, local in EDGES[module]:
        to = _layer(target)
        if to is None or to <= rank:
            continue
        if local and (module, target) in SHIMS:
            continue
        out.append(f"{module}:{line} imports {target}{' (in a function)' if local else ''}")
    return out


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_downwards(module):
    assert _upward(module) == []


def test_the_exceptions_are_still_needed():
    """A shim that went away leaves the list too (the list stays small and true)."""
    used = {(m, t) for m, edges in EDGES.items() for t, _, local in edges if local}
    assert SHIMS <= used, f"stale entries: {sorted(SHIMS - used)}"


def test_no_import_cycles():
    allowed = SHIMS | {tuple(pair) for c in CYCLES for pair in (sorted(c), sorted(c)[::-1])}
    graph = {m: {t for t, _, _ in EDGES[m] if t in MODULES and (m, t) not in allowed and t != m}
             for m in MODULES}
    cycles = []
    for start in graph:  # a cycle through start: start reaches a module that reaches start
        seen, todo = set(), list(graph[start])
        while todo:
            m = todo.pop()
            if m == start:
                cycles.append(start)
                break
            if m not in seen:
                seen.add(m)
                todo.extend(graph[m])
    assert cycles == []


def test_the_checker_sees_every_kind_of_import():
    source = (
        "import numpy as np\n"
        "from ..simulation import simulate\n"
        "from . import learning\n"
        "from .. import errors, simulate as run\n"
        "import roboctrl.plot.timeseries\n"
        "if TYPE_CHECKING:\n"
        "    from ..study import StudyResult\n"
        "_LAZY = {'Report': '..report.document'}\n"
        "def f(mod):\n"
        "    from ..scenario import build\n"
        "    importlib.import_module(f'roboctrl.cli.{mod}')\n"
        "    return importlib.import_module('roboctrl.vision')\n"
    )
    assert imports_in(source, "roboctrl.control") == [
        ("roboctrl.simulation", 2, False),
        ("roboctrl.control.learning", 3, False),
        ("roboctrl.errors", 4, False),
        ("roboctrl.simulation.core", 4, False),
        ("roboctrl.plot.timeseries", 5, False),
        ("roboctrl.report.document", 8, False),
        ("roboctrl.scenario.build", 10, True),
        ("roboctrl.cli", 11, True),
        ("roboctrl.vision", 12, True),
    ]


# -- the deprecated names --------------------------------------------------------------------
MOVED = [
    # (old module, name, new module)
    ("roboctrl.control", "run_iterative_learning", "roboctrl.analysis.learning"),
    ("roboctrl.control", "ILCResult", "roboctrl.analysis.learning"),
    ("roboctrl.control.learning", "run_iterative_learning", "roboctrl.analysis.learning"),
    ("roboctrl.control.learning", "ILCResult", "roboctrl.analysis.learning"),
    ("roboctrl.control", "compare_laws", "roboctrl.simulation.compare"),
    ("roboctrl.control", "ComparisonTable", "roboctrl.simulation.compare"),
    ("roboctrl.control.tracking", "compare_laws", "roboctrl.simulation.compare"),
    ("roboctrl.control.tracking", "ComparisonTable", "roboctrl.simulation.compare"),
    ("roboctrl.analysis.force_file", "analyse_force_file", "roboctrl.scenario.force"),
    ("roboctrl.analysis.exercises", "time_scaling_file", "roboctrl.scenario.exercises"),
    ("roboctrl.analysis.exercises", "contact_force_file", "roboctrl.scenario.exercises"),
    ("roboctrl.analysis", "redundancy_file", "roboctrl.scenario.exercises"),
    ("roboctrl.analysis.redundancy", "redundancy_file", "roboctrl.scenario.exercises"),
    ("roboctrl.study", "load_sweep", "roboctrl.scenario.sweep"),
    ("roboctrl.study", "run_sweep_file", "roboctrl.scenario.sweep"),
    ("roboctrl.study.cli", "load_sweep", "roboctrl.scenario.sweep"),
    ("roboctrl.study.cli", "run_sweep_file", "roboctrl.scenario.sweep"),
    ("roboctrl.vision", "tour_section", "roboctrl.report.vision"),
    ("roboctrl.vision.tour", "tour_section", "roboctrl.report.vision"),
]


@pytest.mark.parametrize("old, name, new", MOVED)
def test_a_moved_name_still_imports_and_warns(old, name, new):
    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning, match=rf"{name} is deprecated .*; use {new}\.{name}"):
        value = getattr(module, name)
    assert value is getattr(importlib.import_module(new), name)
    assert name not in dir(module)  # and `from old import *` leaves it alone
    with pytest.warns(DeprecationWarning):
        exec(f"from {old} import {name}", {})  # noqa: S102 - a fixed import statement


def test_the_warning_points_at_the_callers_line():
    import roboctrl.control

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        roboctrl.control.compare_laws  # noqa: B018 - the access is the test
    assert {pathlib.Path(w.filename).name for w in caught} == {pathlib.Path(__file__).name}


def test_other_missing_names_still_raise_attribute_error():
    import roboctrl.analysis.exercises
    import roboctrl.control

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        roboctrl.control.nope  # noqa: B018
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        roboctrl.analysis.exercises.nope  # noqa: B018


def test_the_drawing_methods_still_draw_and_warn():
    from matplotlib.figure import Figure

    from roboctrl import simulate
    from roboctrl.analysis import lyapunov_along, run_iterative_learning
    from roboctrl.control import PD, IterativeLearning
    from roboctrl.models import Planar2R
    from roboctrl.report.vision import tour_section

    robot = Planar2R()
    res = simulate(robot, PD(100.0, 20.0, [0.0, 0.0]), 0.2, [0.1, 0.1], dt=1e-2,
                   backend="numpy")
    ilc = run_iterative_learning(robot, IterativeLearning(60.0, 30.0, 2.0, [0.3, 0.1]),
                                 [0.0, 0.0], trials=2, settle_time=0.5, dt=1e-2,
                                 backend="numpy")  # what is drawn, not a loop to compile
    servo, _ = tour_section(T=0.2, dt=0.05)
    calls = [(res.plot, "SimulationResult.plot", "plot_result"),
             (ilc.plot, "ILCResult.plot", "plot_ilc"),
             (lyapunov_along(res).plot, "LyapunovTrace.plot", "plot_lyapunov"),
             (servo.plot_features, "VisualServoResult.plot_features", "plot_image_features"),
             (servo.plot_errors, "VisualServoResult.plot_errors", "plot_servo_signals"),
             (servo.plot_path, "VisualServoResult.plot_path", "plot_camera_path")]
    for method, old, new in calls:
        with pytest.warns(DeprecationWarning, match=rf"{old}\(\) is deprecated .*roboctrl\.plot\.{new}"):
            assert isinstance(method(), Figure)
