"""The one on-disk cache of generated modules (roboctrl._cache)."""

from __future__ import annotations

import sys

import pytest

from roboctrl import _cache
from roboctrl._cache import cache_dir, generated_module, load_generated, loops_dir, source_hash
from roboctrl.errors import CacheWarning

SOURCE = "VALUE = 41 + 1\n"


def _forget(name):
    """As if in a new process: drop the module from this one."""
    _cache._MODULES.pop(name, None)
    sys.modules.pop(name, None)


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ROBOCTRL_CACHE", str(tmp_path))
    yield tmp_path
    for name in [n for n in _cache._MODULES if n.startswith("rc_")]:
        _forget(name)


def test_written_once_and_imported(cache):
    mod = generated_module("rc_test", SOURCE)
    assert mod.VALUE == 42 and generated_module("rc_test", SOURCE) is mod
    files = list(cache.glob("rc_test_*.py"))
    assert [f.stem for f in files] == [mod.__name__] and mod.__file__ == str(files[0])
    first, _, body = files[0].read_text().partition("\n")
    assert body == SOURCE and first.endswith(source_hash(mod))
    assert list(cache.glob("*.tmp")) == []


def test_a_lazy_source_is_built_only_when_the_file_is_missing(cache):
    calls = []

    def build():
        calls.append(1)
        return SOURCE

    mod = generated_module("rc_lazy", build, key="k1")
    assert mod.__name__ == "rc_lazy_k1" and mod.VALUE == 42 and calls == [1]
    _forget(mod.__name__)
    again = generated_module("rc_lazy", build, key="k1")
    assert again is not mod and again.VALUE == 42 and calls == [1]  # read from the file
    with pytest.raises(TypeError, match="needs a key"):
        generated_module("rc_lazy", build)


@pytest.mark.parametrize("damage", ["VALUE = 1\n", "VALUE = (\n", ""])
def test_a_damaged_file_is_written_anew(cache, damage):
    mod = generated_module("rc_damaged", lambda: SOURCE, key="k")
    path = cache / "rc_damaged_k.py"
    _forget(mod.__name__)
    first = path.read_text().partition("\n")[0]
    path.write_text(first + "\n" + damage if damage else "")  # edited, broken, truncated
    with pytest.warns(CacheWarning, match="rc_damaged_k.py is damaged"):
        again = generated_module("rc_damaged", lambda: SOURCE, key="k")
    assert again.VALUE == 42 and path.read_text().partition("\n")[2] == SOURCE


def test_a_source_that_does_not_import_raises(cache):
    with pytest.raises(SyntaxError):
        generated_module("rc_broken", "def (:\n")
    assert list(cache.glob("rc_broken_*.py")) == []


def test_unwritable_cache_keeps_the_module_in_memory(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("ROBOCTRL_CACHE", str(blocker / "cache"))
    with pytest.warns(CacheWarning, match="cannot be created"):
        mod = generated_module("rc_memory", SOURCE)
    assert mod.VALUE == 42 and mod.__file__ == ""
    assert load_generated(mod.__name__, "") is mod


def test_load_generated_by_name(cache):
    mod = generated_module("rc_load", SOURCE)
    name, path = mod.__name__, mod.__file__
    assert load_generated(name, path) is mod
    _forget(name)
    assert load_generated(name).VALUE == 42  # from the cache directory
    _forget(name)
    (cache / f"{name}.py").unlink()
    with pytest.raises(ImportError, match=rf"{name} is not in the cache"):
        load_generated(name, path)


def test_compiled_code_lives_in_numba_cache_dir_or_in_the_cache(cache, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert cache_dir() == cache and loops_dir() == cache / "numba"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(cache / "elsewhere"))
    assert loops_dir() == cache / "elsewhere"
