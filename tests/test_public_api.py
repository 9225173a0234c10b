"""The public surface: lazy subpackages, ``dir()``, exceptions in one module, optional
dependencies, ``py.typed`` (issue 18, item 5)."""

import ast
import importlib
import pathlib
import pkgutil
import subprocess
import sys
import tomllib
import types

import numpy as np
import pytest

import roboctrl
from roboctrl import errors
from roboctrl._optional import OPTIONAL, require
from roboctrl.errors import MissingDependencyError, RoboctrlError

SRC = pathlib.Path(roboctrl.__file__).parent
PYPROJECT = SRC.parent.parent / "pyproject.toml"
PACKAGES = ["roboctrl", *(f"roboctrl.{m.name}" for m in pkgutil.iter_modules([str(SRC)]) if m.ispkg)]
SUBPACKAGES = ["models", "trajectory", "control", "simulation", "analysis", "vision", "plot",
               "report", "study", "scenario", "cli", "errors"]


def _fresh(code: str) -> str:
    """Run ``code`` in a new interpreter and return what it prints."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_import_roboctrl_is_light():
    heavy = ("sympy", "numba", "pinocchio", "scipy.integrate", "scipy.interpolate", "matplotlib",
             "roboctrl.simulation")
    loaded = _fresh(f"import sys, roboctrl\nprint([m for m in {heavy!r} if m in sys.modules])")
    assert loaded == "[]"


def test_cli_help_is_light():
    """`roboctrl --help` parses its arguments without SciPy's integrate/interpolate, numba
    or SymPy (each command imports what it needs when it runs)."""
    heavy = ("sympy", "numba", "pinocchio", "scipy.integrate", "scipy.interpolate", "matplotlib")
    code = ("import sys, contextlib, io\nfrom roboctrl.cli.main import main\n"
            "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
            "    main(['--help'])\n"
            f"print([m for m in {heavy!r} if m in sys.modules])")
    assert _fresh(code) == "[]"


def test_subpackages_load_on_first_access():
    assert _fresh("import roboctrl as rc\nprint(rc.models.Planar2R().n)") == "2"
    assert _fresh("from roboctrl import simulate\nprint(simulate.__module__)") == "roboctrl.simulation.core"
    for name in SUBPACKAGES:
        module = getattr(roboctrl, name)
        assert isinstance(module, types.ModuleType) and module.__name__ == f"roboctrl.{name}"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        roboctrl.nope  # noqa: B018


def test_dir_roboctrl_lists_subpackages_and_public_names():
    assert {*SUBPACKAGES, "simulate", "SimulationResult", "__version__"} <= set(dir(roboctrl))


def test_dir_lists_eager_names_too():
    import roboctrl.control

    assert {"PD", "PID", "Controller", "SlotineLi"} <= set(dir(roboctrl.control))


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # names kept under an old home
@pytest.mark.parametrize("name", PACKAGES)
def test_package_all_is_listed_and_resolves(name):
    pkg = importlib.import_module(name)
    public = getattr(pkg, "__all__", None)
    assert public is not None, f"{name} has no __all__"
    assert len(set(public)) == len(public), f"{name}.__all__ repeats a name"
    assert sorted(public) == sorted(set(public) & set(dir(pkg)))
    modules = {m.name for m in pkgutil.iter_modules(pkg.__path__)}
    for attr in public:
        value = getattr(pkg, attr)
        if attr in modules:  # a name that is also a submodule must be that submodule
            assert value is importlib.import_module(f"{name}.{attr}"), f"{name}.{attr}"
        else:
            assert not isinstance(value, types.ModuleType), f"{name}.{attr} is a module"


def test_every_public_exception_is_defined_in_errors():
    """No module but errors.py defines a public exception class (private control-flow
    signals such as ``_NonFinite`` never reach a user)."""
    misplaced = []
    for path in SRC.rglob("*.py"):
        if path.name == "errors.py" and path.parent == SRC:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                bases = [ast.unparse(b) for b in node.bases]
                if any(b.endswith(("Error", "Exception", "Warning")) for b in bases):
                    misplaced.append(f"{path.relative_to(SRC)}:{node.lineno} {node.name}")
    assert misplaced == []
    for name in errors.__all__:
        assert issubclass(getattr(errors, name), RoboctrlError)


def test_moved_exceptions_are_the_same_objects():
    import roboctrl.scenario
    import roboctrl.scenario.build
    import roboctrl.vision
    import roboctrl.vision.ibvs

    assert roboctrl.scenario.ScenarioError is roboctrl.scenario.build.ScenarioError is errors.ScenarioError
    assert (roboctrl.vision.FeatureVisibilityError is roboctrl.vision.ibvs.FeatureVisibilityError
            is errors.FeatureVisibilityError)
    assert issubclass(errors.FeatureVisibilityError, errors.SimulationError)
    assert issubclass(errors.ScenarioError, ValueError)


def test_py_typed_is_shipped():
    assert (SRC / "py.typed").is_file()
    data = tomllib.loads(PYPROJECT.read_text())["tool"]["setuptools"]["package-data"]["roboctrl"]
    assert "py.typed" in data


# -- optional dependencies -------------------------------------------------------------------
def test_optional_table_matches_the_extras():
    extras = tomllib.loads(PYPROJECT.read_text())["project"]["optional-dependencies"]
    for module, (_, dist, extra) in OPTIONAL.items():
        names = {req.split(";")[0].split("[")[0].split(">")[0].split("=")[0].split("<")[0].strip()
                 for req in extras[extra]}
        assert dist in names, f"{module}: {dist} is not in the extra {extra!r}"


def test_require_returns_the_module():
    pd = pytest.importorskip("pandas")
    assert require("pandas", "a test") is pd


@pytest.mark.parametrize("module", sorted(OPTIONAL))
def test_missing_dependency_names_the_extra(monkeypatch, module):
    monkeypatch.setitem(sys.modules, module, None)  # None: importing it raises ImportError
    label, _, extra = OPTIONAL[module]
    with pytest.raises(MissingDependencyError) as info:
        require(module, "Feature")
    err = info.value
    assert str(err) == f"Feature needs {label}: pip install 'roboctrl[{extra}]'"
    assert isinstance(err, ImportError) and isinstance(err, RoboctrlError)
    assert (err.name, err.extra, err.feature) == (module, extra, "Feature")
    assert isinstance(err.__cause__, ImportError)


def test_urdf_robot_without_pinocchio(monkeypatch):
    from roboctrl.models.urdf import URDFRobot

    monkeypatch.setitem(sys.modules, "pinocchio", None)
    message = r"^URDFRobot needs Pinocchio: pip install 'roboctrl\[urdf\]'$"
    with pytest.raises(MissingDependencyError, match=message):
        URDFRobot.builtin("2r")


def test_to_dataframe_without_pandas(monkeypatch):
    from roboctrl.simulation import SimulationResult

    z = np.zeros((2, 2))
    result = SimulationResult(t=np.zeros(2), q=z, dq=z, z=np.zeros((2, 0)), tau=z)
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(MissingDependencyError, match=r"^SimulationResult.to_dataframe needs pandas: "):
        result.to_dataframe()


def test_study_without_its_extra(monkeypatch):
    from roboctrl.control import PDGravityCompensation
    from roboctrl.models import Planar2R
    from roboctrl.study import StudyResult, sweep

    robot = Planar2R()
    law = PDGravityCompensation(robot, 100.0, 20.0, [0.5, 0.5])
    kw = dict(gains={"Kp1": [60.0, 150.0]}, t_final=0.02, q0=[0.0, 0.0], dt=0.01, progress=False)
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(MissingDependencyError, match=r"^sweep on a Dask cluster needs dask.distributed: "
                                                     r"pip install 'roboctrl\[study\]'$"):
        sweep(robot, law, client="tcp://127.0.0.1:1", **kw)
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(MissingDependencyError, match=r"^sweep needs pandas: "):
        sweep(robot, law, **kw)
    monkeypatch.setitem(sys.modules, "xarray", None)
    empty = StudyResult(frame=None, variables=(), metrics=(), draws=1, executor="local", wall_time=0.0)
    with pytest.raises(MissingDependencyError, match=r"^StudyResult.to_xarray needs xarray: "):
        empty.to_xarray()
