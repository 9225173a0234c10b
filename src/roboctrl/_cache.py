"""The one on-disk cache of roboctrl: generated modules and compiled loops.

- :func:`cache_dir` is where generated source (the symbolic models' modules) is written:
  ``$ROBOCTRL_CACHE`` (default ``~/.cache/roboctrl``).
- :func:`generated_module` writes a module's source there once, atomically
  (write-then-rename), as ``<prefix>_<key>.py`` (``key`` defaults to a hash of the source;
  a caller that can name its module before producing the source passes the key and a
  callable, so that a warm cache never builds the source), and imports it. The file's
  first line carries the SHA-256 of the source: a damaged file (truncated, edited) is
  detected on import and written anew, once. Where the cache cannot be written, the module
  lives in memory for the process. :func:`load_generated` finds a module again by name
  (unpickling in another process), :func:`source_hash` gives the hash of its source.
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
import threading
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["cache_dir", "generated_module", "load_generated", "source_hash",
           "keyed_function_cache"]


def cache_dir() -> Path:
    """Directory of the generated-code cache: ``$ROBOCTRL_CACHE`` or ``~/.cache/roboctrl``."""
    return Path(os.environ.get("ROBOCTRL_CACHE") or Path.home() / ".cache" / "roboctrl")


_HEADER = "# roboctrl generated module; sha256 of the rest: "
_MODULES: dict[str, types.ModuleType] = {}
_HASHES: dict[str, str] = {}


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _intact(path: Path) -> str | None:
    """The source stored in ``path``, or ``None`` when it is missing or damaged (its text
    does not match the hash of its first line)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    first, _, body = text.partition("\n")
    if first != _HEADER + _digest(body):
        return None
    return body


def _write(path: Path, source: str) -> None:
    """Write ``source`` (with its hash line) to ``path`` atomically: concurrent writers of
    the same module are harmless, and a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(f"{_HEADER}{_digest(source)}\n{source}")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _import(path: Path, name: str, source: str) -> types.ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # numba and pickling look the module up by name
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    return _keep(mod, source)


def _in_memory(name: str, source: str) -> types.ModuleType:
    """The module of ``source`` without a file (``__file__`` is empty)."""
    mod = types.ModuleType(name)
    mod.__file__ = ""
    exec(compile(source, f"<roboctrl generated {name}>", "exec"), mod.__dict__)
    sys.modules[name] = mod
    return _keep(mod, source)


def _keep(mod: types.ModuleType, source: str) -> types.ModuleType:
    _MODULES[mod.__name__] = mod
    _HASHES[mod.__name__] = _digest(source)
    return mod


# one thread at a time loads a module: a module is registered in sys.modules before its
# code runs, and a second thread must not pick it up half-loaded
_LOAD = threading.RLock()


def generated_module(prefix: str, source: str | Callable[[], str], *,
                     key: str | None = None) -> types.ModuleType:
    """Import the generated ``source`` as module ``<prefix>_<key>`` from the cache.

    ``source`` is the text, or a callable returning it, called only when the file must be
    written; ``key`` names the module (default: a hash of the text, which a callable
    source therefore needs). The file is written once (atomically); a damaged file, or one
    whose text differs from a given ``source`` text, is written anew, once; where the cache
    cannot be written, the module lives in memory only (for this process)."""
    if key is None:
        if callable(source):
            raise TypeError("generated_module: a source given as a callable needs a key")
        key = _digest(source)[:16]
    name = f"{prefix}_{key}"
    mod = _MODULES.get(name)
    if mod is not None:
        return mod
    with _LOAD:
        return _MODULES.get(name) or _generate(name, source)


def _generate(name, source):
    path = cache_dir() / f"{name}.py"
    text = source if isinstance(source, str) else None
    stored = _intact(path)
    for attempt in (0, 1):
        if stored is None or (text is not None and stored != text):
            if text is None:
                text = source()
            try:
                _write(path, text)
            except OSError:  # read-only cache: keep the code in memory for this process
                return _in_memory(name, text)
            stored = text
        try:
            return _import(path, name, stored)
        except Exception:
            path.unlink(missing_ok=True)  # it does not import: write it anew, once
            if attempt:
                raise
            stored = None


def load_generated(name: str, path: str | os.PathLike | None = None) -> types.ModuleType:
    """The generated module ``name`` of this process, or imported from ``path`` (default:
    its file in :func:`cache_dir`), e.g. when a model is unpickled in another process.

    Raises :class:`ImportError` when the file is missing or damaged."""
    mod = _MODULES.get(name)
    if mod is not None:
        return mod
    with _LOAD:
        return _MODULES.get(name) or _load(name, path)


def _load(name, path):
    where = Path(path) if path else cache_dir() / f"{name}.py"
    stored = _intact(where)
    if stored is None:
        raise ImportError(
            f"the generated module {name} is not in the cache ({where} is missing or "
            f"damaged); a process that unpickles it needs the cache of the process that "
            f"generated it (set ROBOCTRL_CACHE to a directory both can read)", name=name)
    return _import(where, name, stored)


def source_hash(module: types.ModuleType) -> str:
    """SHA-256 (hex) of the source of a module made by :func:`generated_module`."""
    return _HASHES[module.__name__]


def keyed_function_cache(py_func: Callable, key: str) -> Any:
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
