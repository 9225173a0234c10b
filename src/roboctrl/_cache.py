"""The one on-disk cache of roboctrl: generated modules and compiled loops.

- :func:`cache_dir` is where generated source (symbolic models) is written:
  ``$ROBOCTRL_CACHE`` (default ``~/.cache/roboctrl``).
- :func:`generated_module` writes a module's source there once, atomically
  (write-then-rename), under a name that hashes its text, and imports it; a read-only
  cache keeps the module in memory for the process.
- :func:`keyed_function_cache` gives a compiled loop (a numba closure over other kernels)
  an on-disk entry named by its stable key (:func:`roboctrl.kernel.kernel_key`), in numba's
  own cache directory (``__pycache__`` beside the module, or ``$NUMBA_CACHE_DIR``).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
import types
from pathlib import Path

__all__ = ["cache_dir", "generated_module", "keyed_function_cache"]


def cache_dir() -> Path:
    """Directory of the generated-code cache: ``$ROBOCTRL_CACHE`` or ``~/.cache/roboctrl``."""
    return Path(os.environ.get("ROBOCTRL_CACHE") or Path.home() / ".cache" / "roboctrl")


_MODULES: dict[str, types.ModuleType] = {}


def _import_file(path: Path, name: str) -> types.ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # numba and pickling look the module up by name
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    return mod


def generated_module(prefix: str, source: str) -> types.ModuleType:
    """Import the generated ``source`` as module ``<prefix>_<hash>`` from the cache.

    The file is written once (atomically); a file that fails to import is removed and
    written anew; where the cache cannot be written, the module lives in memory only."""
    key = hashlib.sha256(source.encode()).hexdigest()[:16]
    name = f"{prefix}_{key}"
    mod = _MODULES.get(name) or sys.modules.get(name)
    if mod is not None:
        return mod
    path = cache_dir() / f"{name}.py"
    for attempt in range(2):
        try:
            if not path.exists():
                path.parent.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
                with os.fdopen(fd, "w", encoding="utf-8") as fh:
                    fh.write(source)
                os.replace(tmp, path)  # atomic: concurrent writers are harmless
        except OSError:  # read-only cache: keep the code in memory for this process
            mod = types.ModuleType(name)
            mod.__file__ = ""
            exec(compile(source, f"<roboctrl generated {name}>", "exec"), mod.__dict__)
            break
        try:
            if path.read_text(encoding="utf-8") != source:
                raise ImportError("the cached file differs from its source")
            mod = _import_file(path, name)
            break
        except Exception:
            path.unlink(missing_ok=True)  # a damaged entry: write it anew once
            if attempt:
                raise
    _MODULES[name] = mod
    return mod


def keyed_function_cache(py_func, key: str):
    """A numba cache for the closure ``py_func`` whose entries are named by ``key``.

    Returns ``None`` (no disk cache) where numba has no cache location for the function."""
    from numba.core.caching import FunctionCache

    class _KeyedCache(FunctionCache):
        def _index_key(self, sig, codegen):
            code = hashlib.sha256(self._py_func.__code__.co_code).hexdigest()
            return (sig, codegen.magic_tuple(), (code, hashlib.sha256(key.encode()).hexdigest()))

    try:
        return _KeyedCache(py_func)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return None
