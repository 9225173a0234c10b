"""The on-disk cache is private, heals when damaged and survives being read-only.

A cache directory owned by another user, or writable by group or others, is refused
(nothing is imported or unpickled from it); a damaged entry (generated module, numba index
or data file) is one warning and a rebuild; a read-only cache directory is one warning and
compilation in memory. The end-to-end test runs fresh processes on one cache: cold,
damaged, read-only warm and read-only cold, and compares their numbers with each other and
with the closed-form inertia and gravity of a planar 2R arm.

Root ignores file modes, so as root (CI containers) a read-only directory is simulated by
:func:`deny_writes` (every write inside it fails with EACCES, as ``chmod 0500`` gives any
other user), and a foreign owner by ``chown``; as another user the real ``chmod`` is used
and a foreign owner is simulated by the process's uid.
"""

from __future__ import annotations

import inspect
import json
import os
import pickle
import stat
import subprocess
import sys
import tempfile
import textwrap
import warnings

import numpy as np
import pytest

from roboctrl import _cache
from roboctrl._cache import (
    function_cache,
    generated_module,
    keyed_function_cache,
    load_generated,
)
from roboctrl.errors import CacheError, CacheWarning

ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
pytestmark = pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX owners and modes")

SOURCE = "VALUE = 41 + 1\n"


def deny_writes(root, setattr):
    """Make every write inside ``root`` fail with EACCES (``setattr`` installs the guards:
    ``monkeypatch.setattr`` in this process, the builtin in a child)."""
    import builtins
    import io
    import os

    root = os.path.abspath(root) + os.sep

    def inside(path):
        return (isinstance(path, (str, bytes, os.PathLike))
                and os.path.abspath(os.fsdecode(path)).startswith(root))

    def guard(real, npaths, writes):
        def guarded(*args, **kwargs):
            if any(inside(p) for p in args[:npaths]) and writes(*args, **kwargs):
                raise PermissionError(13, "Permission denied", os.fsdecode(args[0]))
            return real(*args, **kwargs)
        return guarded

    def always(*args, **kwargs):
        return True

    def os_flags(path, flags, *args, **kwargs):
        return bool(flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT))

    def file_mode(file, mode="r", *args, **kwargs):
        return any(c in mode for c in "wax+")

    for mod, name, npaths, writes in [
            (os, "open", 1, os_flags), (os, "mkdir", 1, always), (os, "unlink", 1, always),
            (os, "remove", 1, always), (os, "rmdir", 1, always), (os, "replace", 2, always),
            (os, "rename", 2, always), (builtins, "open", 1, file_mode),
            (io, "open", 1, file_mode)]:
        setattr(mod, name, guard(getattr(mod, name), npaths, writes))


def _tree(root):
    return [root] + [os.path.join(d, s) for d, subs, _ in os.walk(root) for s in subs]


@pytest.fixture
def read_only(monkeypatch):
    """``read_only(path)``: the directory tree at ``path`` cannot be written."""
    made = []

    def make(root):
        for d in _tree(str(root)):
            os.chmod(d, 0o500)
            made.append(d)
        if ROOT:
            deny_writes(root, monkeypatch.setattr)

    yield make
    for d in made:
        os.chmod(d, 0o700)


@pytest.fixture
def foreign(monkeypatch):
    """``foreign(path)``: the directory at ``path`` belongs to another user."""
    def make(path):
        if ROOT:
            os.chown(path, 65534, 65534)
        else:  # this process takes another uid than the directory's owner
            uid = os.getuid() + 1
            monkeypatch.setattr(os, "getuid", lambda: uid)
    return make


@pytest.fixture(autouse=True)
def fresh(tmp_path, monkeypatch):
    """A private cache of this test, and the once-per-process state of a new process."""
    monkeypatch.setenv("ROBOCTRL_CACHE", str(tmp_path / "rc"))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(_cache, "_WARNED", set())
    monkeypatch.setattr(_cache, "_WRITABLE", {})
    yield
    for name in [n for n in _cache._MODULES if n.startswith("rc_")]:
        _forget(name)


def _forget(name):
    """As if in a new process: drop the module from this one."""
    _cache._MODULES.pop(name, None)
    sys.modules.pop(name, None)


def _new_process():
    """As if in a new process: nothing known about the cache directories."""
    _cache._WARNED.clear()
    _cache._WRITABLE.clear()


def _cache_warnings(record):
    return [str(w.message) for w in record if issubclass(w.category, CacheWarning)]


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


# --------------------------------------------------------------------------------------
# a private directory
# --------------------------------------------------------------------------------------
def test_directories_are_created_private_with_their_parents(tmp_path, monkeypatch):
    monkeypatch.setenv("ROBOCTRL_CACHE", str(tmp_path / "a" / "b" / "rc"))
    old = os.umask(0)  # the mode is not left to the umask
    try:
        generated_module("rc_private", SOURCE)
    finally:
        os.umask(old)
    for d in (tmp_path / "a", tmp_path / "a" / "b", tmp_path / "a" / "b" / "rc"):
        assert _mode(d) == 0o700, d


def _plant(directory, name):
    """A module in ``directory`` with a valid hash line whose code leaves a mark."""
    mark = directory / f"{name}.ran"
    body = f"open({str(mark)!r}, 'w').close()\nVALUE = 666\n"
    path = directory / f"{name}.py"
    path.write_text(f"{_cache._HEADER}{_cache._digest(body)}\n{body}")
    return path, mark


def test_a_directory_of_another_user_is_refused(tmp_path, foreign):
    rc = tmp_path / "rc"
    rc.mkdir(mode=0o700)
    path, mark = _plant(rc, "rc_planted_k")
    foreign(rc)
    with pytest.raises(CacheError) as err:
        generated_module("rc_planted", lambda: SOURCE, key="k")
    msg = str(err.value)
    assert str(rc) in msg and "owned by uid" in msg and "ROBOCTRL_CACHE" in msg
    assert "\n" not in msg and len(msg) < 300 + len(str(rc))
    with pytest.raises(CacheError, match="owned by uid"):  # unpickling a model: same check
        load_generated("rc_planted_k", path)
    assert not mark.exists() and "rc_planted_k" not in sys.modules


@pytest.mark.parametrize("mode", [0o770, 0o707, 0o777, 0o1777], ids=oct)
def test_a_directory_writable_by_group_or_others_is_refused(tmp_path, mode):
    rc = tmp_path / "rc"
    rc.mkdir()
    path, mark = _plant(rc, "rc_planted_k")
    os.chmod(rc, mode)
    who = {0o770: "group", 0o707: "others"}.get(mode, "group and others")
    with pytest.raises(CacheError, match=rf"writable by {who} \(mode {mode:o}\).*chmod 700"):
        generated_module("rc_planted", lambda: SOURCE, key="k")
    with pytest.raises(CacheError):
        load_generated("rc_planted_k", path)
    assert not mark.exists()
    os.chmod(rc, 0o700)  # the fix the message gives
    assert generated_module("rc_fixed", SOURCE).VALUE == 42


def test_no_fallback_to_a_shared_directory(tmp_path, monkeypatch):
    """No cache directory can be made: the code lives in memory, nothing lands in /tmp."""
    home = tmp_path / "home"
    home.write_text("")  # not a directory: ~/.cache cannot be created
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.delenv("ROBOCTRL_CACHE")
    before = set(os.listdir(tempfile.gettempdir()))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        a = generated_module("rc_homeless_a", SOURCE)
        b = generated_module("rc_homeless_b", SOURCE + "OTHER = 1\n")
    assert a.VALUE == b.VALUE == 42 and a.__file__ == b.__file__ == ""
    assert len(_cache_warnings(record)) == 1, _cache_warnings(record)
    assert "cannot be created" in _cache_warnings(record)[0]
    new = set(os.listdir(tempfile.gettempdir())) - before
    assert not [n for n in new if "roboctrl" in n or n.startswith("rc")]


# --------------------------------------------------------------------------------------
# generated modules: damaged, read-only
# --------------------------------------------------------------------------------------
def test_a_damaged_module_is_one_warning_and_written_anew(tmp_path):
    mod = generated_module("rc_damaged", lambda: SOURCE, key="k")
    path = tmp_path / "rc" / "rc_damaged_k.py"
    _forget(mod.__name__)
    path.write_bytes(path.read_bytes()[:-5])  # truncated
    with pytest.warns(CacheWarning, match=r"rc_damaged_k\.py is damaged"):
        again = generated_module("rc_damaged", lambda: SOURCE, key="k")
    assert again.VALUE == 42 and path.read_text().partition("\n")[2] == SOURCE


def test_a_read_only_cache_reads_what_it_holds_and_keeps_the_rest_in_memory(
        tmp_path, read_only):
    warm = generated_module("rc_warm", SOURCE)
    name, file = warm.__name__, warm.__file__
    _forget(name)
    read_only(tmp_path / "rc")
    _new_process()
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        again = generated_module("rc_warm", SOURCE)
        new = generated_module("rc_cold", "VALUE = 7\n")
        other = generated_module("rc_cold2", "VALUE = 8\n")
    assert again.VALUE == 42 and again.__file__ == file  # read from the read-only cache
    assert (new.VALUE, other.VALUE) == (7, 8) and new.__file__ == other.__file__ == ""
    assert len(_cache_warnings(record)) == 1, _cache_warnings(record)
    assert "is read-only" in _cache_warnings(record)[0]
    assert sorted(p.name for p in (tmp_path / "rc").iterdir()) == [f"{name}.py"]


# --------------------------------------------------------------------------------------
# compiled kernels (numba): damaged, refused, read-only
# --------------------------------------------------------------------------------------
KERNEL = "def f(x):\n    return 2.0 * x + 1.0\n"


@pytest.fixture
def kernel_module(tmp_path, monkeypatch):
    """A module file with a kernel ``f``, imported from ``tmp_path/src``."""
    import importlib

    src = tmp_path / "src"
    src.mkdir()
    name = f"rc_kmod_{tmp_path.name}"
    (src / f"{name}.py").write_text(KERNEL)
    monkeypatch.syspath_prepend(str(src))
    mod = importlib.import_module(name)
    yield mod
    _forget(name)


def _compiled(fn, key=None):
    """A fresh dispatcher of ``fn`` on the roboctrl disk cache (as in a new process)."""
    from numba import njit

    disp = njit(cache=False)(fn)
    disp._cache = function_cache(fn) if key is None else keyed_function_cache(fn, key)
    return disp


def _call(fn, key=None):
    """``(f(3), loaded from disk, CacheWarning messages)``."""
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        disp = _compiled(fn, key)
        value = disp(3.0)
    return value, bool(disp.stats.cache_hits), _cache_warnings(record)


def _entry(disp, ext):
    (path,) = [os.path.join(disp.stats.cache_path, f) for f in os.listdir(disp.stats.cache_path)
               if f.endswith(ext)]
    return path


@pytest.mark.parametrize("key", [None, "a-loop-key"], ids=["kernel", "keyed"])
@pytest.mark.parametrize("ext", [".nbi", ".nbc"])
@pytest.mark.parametrize("damage", ["truncate", "flip", "empty"])
def test_a_damaged_numba_entry_is_one_warning_and_a_recompile(kernel_module, ext, damage, key):
    f = kernel_module.f
    assert _call(f, key) == (7.0, False, [])
    assert _call(f, key) == (7.0, True, [])  # the next process loads it
    path = _entry(_compiled(f, key), ext)
    raw = open(path, "rb").read()
    raw = {"truncate": raw[: len(raw) // 2], "empty": b"",
           "flip": raw[:-9] + bytes([raw[-9] ^ 0xFF]) + raw[-8:]}[damage]
    open(path, "wb").write(raw)
    value, hit, warned = _call(f, key)
    assert (value, hit) == (7.0, False) and len(warned) == 1 and "is damaged" in warned[0]
    assert _call(f, key) == (7.0, True, [])  # healed: stored anew


def test_a_sealed_index_that_does_not_unpickle_is_damaged(kernel_module):
    _call(kernel_module.f)
    path = _entry(_compiled(kernel_module.f), ".nbi")
    open(path, "wb").write(_cache._seal(b"not a pickle"))
    value, hit, warned = _call(kernel_module.f)
    assert (value, hit) == (7.0, False) and len(warned) == 1 and "UnpicklingError" in warned[0]
    assert _call(kernel_module.f) == (7.0, True, [])


def test_keyed_entries_are_named_by_their_key(kernel_module):
    def make(c):
        def g(x):
            return x + c
        return g

    assert _call(make(1.0), "one")[:2] == (4.0, False)
    assert _call(make(1.0), "one")[:2] == (4.0, True)
    assert _call(make(2.0), "two")[:2] == (5.0, False)  # same code, other key: its own entry
    assert _call(make(2.0), "two")[:2] == (5.0, True)


class _Mark:
    """Unpickling it leaves a mark (as planted code would run)."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


def test_numba_entries_in_a_foreign_directory_are_not_unpickled(kernel_module, tmp_path,
                                                                foreign, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    disp = _compiled(kernel_module.f)
    disp(3.0)
    mark = str(tmp_path / "ran")
    index = _entry(disp, ".nbi")  # an index whose unpickling runs code, validly sealed
    open(index, "wb").write(_cache._seal(pickle.dumps(_Mark(mark))))
    foreign(disp.stats.cache_path)
    with pytest.raises(CacheError, match=r"owned by uid .* set NUMBA_CACHE_DIR"):
        _compiled(kernel_module.f)
    assert not os.path.exists(mark)


def test_a_read_only_numba_cache_is_one_warning(kernel_module, tmp_path, read_only):
    import importlib

    assert _call(kernel_module.f)[:2] == (7.0, False)
    read_only(tmp_path / "rc")
    _new_process()
    (tmp_path / "src" / "rc_kmod_other.py").write_text(KERNEL.replace("2.0", "3.0"))
    other = importlib.import_module("rc_kmod_other")
    try:
        calls = [_call(kernel_module.f), _call(other.f), _call(other.f)]
    finally:
        _forget("rc_kmod_other")
    # the warm entry is read; the new one is compiled in memory, each time
    assert [c[:2] for c in calls] == [(7.0, True), (10.0, False), (10.0, False)]
    warned = [w for c in calls for w in c[2]]
    assert len(warned) == 1 and "is read-only" in warned[0], warned


def test_a_cache_that_turns_read_only_is_one_warning(kernel_module, tmp_path, read_only):
    """Written to earlier in the process, then read-only: saving fails, nothing crashes."""
    import importlib

    assert _call(kernel_module.f)[:2] == (7.0, False)
    generated_module("rc_before", SOURCE)
    (tmp_path / "src" / "rc_kmod_late.py").write_text(KERNEL.replace("2.0", "4.0"))
    late = importlib.import_module("rc_kmod_late")  # its entries beside those of f
    read_only(tmp_path / "rc")
    try:
        value, hit, warned = _call(late.f)
    finally:
        _forget("rc_kmod_late")
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        after = generated_module("rc_after", "VALUE = 5\n")
    assert (value, hit) == (13.0, False) and after.VALUE == 5 and after.__file__ == ""
    warned += _cache_warnings(record)
    assert len(warned) == 1 and "cannot be written" in warned[0], warned


# --------------------------------------------------------------------------------------
# end to end: fresh processes on one cache
# --------------------------------------------------------------------------------------
RUN = textwrap.dedent("""
    import json, sys, warnings
    warnings.simplefilter("always")
    import numpy as np
    import roboctrl
    from roboctrl.control import PD
    from roboctrl.models.symbolic import planar

    arm = planar(2).numeric(l1=1.0, l2=0.8, m1=2.0, m2=1.0, dc1=0.5, dc2=0.4, I1=0.1,
                            I2=0.05, g0=9.81)
    q = np.array([0.3, -0.2])
    k = arm.kernel()
    M, g = np.zeros((2, 2)), np.zeros(2)
    k.inertia(q, k.p, M)
    k.gravity(q, k.p, g)
    out = {"M": arm.inertia(q).tolist(), "Mk": M.tolist(), "g": g.tolist(),
           "file": arm.module.__file__}
    if sys.argv[1:] == ["simulate"]:  # the compiled loop too
        law = PD(Kp=50.0, Kd=10.0, q_d=[0.5, 0.1])
        run = roboctrl.simulate(arm, law, 0.05, [0.0, 0.0], backend="compiled")
        ref = roboctrl.simulate(arm, law, 0.05, [0.0, 0.0], backend="numpy")
        out.update(q=np.ravel(run.q[-1]).tolist(), backend=run.backend,
                   numpy_q=np.ravel(ref.q[-1]).tolist())
    print(json.dumps(out))
""")


def _run(tmp_path, cache, read_only=(), simulate=True):
    script = tmp_path / "run.py"
    script.write_text("import os\n" + inspect.getsource(deny_writes) + textwrap.dedent("""
        for d in filter(None, os.environ.get("RC_READ_ONLY", "").split(os.pathsep)):
            if os.geteuid() == 0:
                deny_writes(d, setattr)
    """) + RUN)
    env = {**os.environ, "ROBOCTRL_CACHE": str(cache), "OMP_NUM_THREADS": "1",
           "RC_READ_ONLY": os.pathsep.join(map(str, read_only))}
    env.pop("NUMBA_CACHE_DIR", None)  # the compiled code under ROBOCTRL_CACHE/numba
    done = subprocess.run([sys.executable, "-W", "always", str(script)]
                          + ["simulate"] * simulate, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    warned = [line for line in done.stderr.splitlines() if "CacheWarning" in line]
    return out, warned


def _numbers(out):
    return {k: out.get(k) for k in ("M", "Mk", "g", "q")}


@pytest.mark.slow  # four processes generating and compiling from empty caches (10 s)
def test_damaged_and_read_only_caches_give_the_same_numbers(tmp_path, read_only):
    cache = tmp_path / "cache"
    first, warned = _run(tmp_path, cache)
    assert warned == [] and first["backend"] == "compiled"
    assert first["file"].startswith(str(cache))
    # the closed form of the planar 2R arm
    l1, m1, m2, dc1, dc2, I1, I2, g0 = 1.0, 2.0, 1.0, 0.5, 0.4, 0.1, 0.05, 9.81
    q1, q2 = 0.3, -0.2
    m12 = I2 + m2 * (dc2**2 + l1 * dc2 * np.cos(q2))
    M = [[I1 + I2 + m1 * dc1**2 + m2 * (l1**2 + dc2**2 + 2 * l1 * dc2 * np.cos(q2)), m12],
         [m12, I2 + m2 * dc2**2]]
    g2 = g0 * m2 * dc2 * np.cos(q1 + q2)
    np.testing.assert_allclose(first["M"], M, rtol=1e-13)
    np.testing.assert_allclose(first["Mk"], M, rtol=1e-13)
    np.testing.assert_allclose(first["g"], [g0 * (m1 * dc1 + m2 * l1) * np.cos(q1) + g2, g2],
                               rtol=1e-13)
    np.testing.assert_allclose(first["q"], first["numpy_q"], atol=1e-12)

    # damage: the generated module, a kernel's index, another kernel's data file (a loop's
    # entries are the same files, see test_a_damaged_numba_entry_is_one_warning_and_...)
    assert len(list(cache.glob("numba/rc-simulation_*/loop.*.nbi"))) == 1  # the loop's
    (module,) = cache.glob("roboctrl_sym_*.py")
    module.write_bytes(module.read_bytes()[:-40])
    (gravity_index,) = cache.glob("numba/rc-*/roboctrl_sym_*.k_gravity-*.nbi")
    gravity_index.write_bytes(b"\x80\x05garbage")
    (inertia_data,) = cache.glob("numba/rc-*/roboctrl_sym_*.k_inertia-*.nbc")
    inertia_data.write_bytes(inertia_data.read_bytes()[:100])
    healed, warned = _run(tmp_path, cache)
    assert _numbers(healed) == _numbers(first)
    assert len(warned) == 3 and all("is damaged" in w for w in warned), warned
    for damaged in (module, gravity_index, inertia_data):
        assert any(damaged.name in w for w in warned), (damaged, warned)

    # read-only and warm: one warning, every entry read (the damaged ones were rewritten)
    read_only(cache)
    warm, warned = _run(tmp_path, cache, read_only=[cache])
    assert _numbers(warm) == _numbers(first) and warm["file"] == first["file"]
    assert len(warned) == 1 and "is read-only" in warned[0], warned

    # read-only and empty: one warning, everything generated and compiled in memory (the
    # model's kernels; a loop the same way, see test_a_read_only_numba_cache_is_one_warning)
    empty = tmp_path / "empty"
    empty.mkdir(mode=0o700)
    read_only(empty)
    cold, warned = _run(tmp_path, empty, read_only=[empty], simulate=False)
    assert _numbers(cold) == {**_numbers(first), "q": None} and cold["file"] == ""
    assert len(warned) == 1 and "is read-only" in warned[0], warned
    assert os.listdir(empty) == []
