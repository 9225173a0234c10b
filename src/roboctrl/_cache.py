"""The one on-disk cache of roboctrl: generated modules and compiled kernels and loops.

Where
    Generated source (the symbolic models' modules) is written to :func:`cache_dir`
    (``$ROBOCTRL_CACHE``, default ``~/.cache/roboctrl``); the machine code of roboctrl's
    compiled kernels and loops to :func:`loops_dir` (``$NUMBA_CACHE_DIR``, default
    ``cache_dir()/numba``), one sub-directory per source folder.

What it guarantees
    - *Private.* Every directory the cache creates is created with mode 0700 (its missing
      parents too). Before anything is read from a directory, it is checked to be owned
      by this user and not writable by group or others; otherwise :class:`CacheError`
      names the directory, its owner and mode and the fix (``chmod 700 …`` or another
      ``ROBOCTRL_CACHE``), and nothing is imported or unpickled from it. There is no
      fallback to a shared or predictable location (``/tmp``).
    - *Atomic.* An entry is written to a temporary file in its directory, then renamed:
      a reader never sees half an entry, concurrent writers of one entry are harmless.
    - *Checked.* Every entry carries the SHA-256 of its content (a generated module on its
      first line; an index or data file of compiled code in a header), checked on load.
      A damaged entry (truncated, edited, unreadable, not unpicklable) is one
      :class:`CacheWarning` and a rebuild (the module written anew, the kernel compiled
      anew and stored again), never a crash.
    - *Read-only is not an error.* A cache directory that cannot be created or written
      is one :class:`CacheWarning` per process; what it holds intact is still used, what
      it lacks is generated and compiled in memory, for this process.

API
    :func:`generated_module` writes a module's source once, as ``<prefix>_<key>.py``
    (``key`` defaults to a hash of the source; a caller that can name its module before
    producing the source passes the key and a callable, so that a warm cache never builds
    the source), and imports it; :func:`load_generated` finds it again by name (unpickling
    in another process), :func:`source_hash` gives the hash of its source.
    :func:`function_cache` is the on-disk cache of a module-level kernel
    (:func:`roboctrl.kernel.jit`), :func:`keyed_function_cache` that of a compiled loop (a
    numba closure over other kernels) whose entries are named by its stable key
    (:func:`roboctrl.kernel.kernel_key`).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import inspect
import io
import os
import pickle
import stat
import sys
import tempfile
import threading
import types
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .errors import CacheError, CacheWarning

__all__ = ["cache_dir", "loops_dir", "generated_module", "load_generated", "source_hash",
           "function_cache", "keyed_function_cache"]


def cache_dir() -> Path:
    """Directory of the generated-code cache: ``$ROBOCTRL_CACHE`` or ``~/.cache/roboctrl``."""
    return Path(os.environ.get("ROBOCTRL_CACHE") or Path.home() / ".cache" / "roboctrl")


def loops_dir() -> Path:
    """Directory of the compiled kernels and loops: ``$NUMBA_CACHE_DIR`` or
    ``cache_dir()/numba``."""
    numba_dir = os.environ.get("NUMBA_CACHE_DIR")
    return Path(numba_dir) if numba_dir else cache_dir() / "numba"


# ---------------------------------------------------------------------------------------
# private directories
# ---------------------------------------------------------------------------------------
_WRITABLE: dict[str, bool] = {}  # directory -> can be written (probed once per process)
_WARNED: set = set()


def _warn_once(key: Any, message: str) -> None:
    if key not in _WARNED:
        _WARNED.add(key)
        warnings.warn(message, CacheWarning, stacklevel=3)


def _env_of(path: Path) -> str:
    """The variable that moves ``path``: ``NUMBA_CACHE_DIR`` or ``ROBOCTRL_CACHE``."""
    numba_dir = os.environ.get("NUMBA_CACHE_DIR")
    if numba_dir and _within(path, Path(numba_dir)):
        return "NUMBA_CACHE_DIR"
    return "ROBOCTRL_CACHE"


def _within(path: Path, root: Path) -> bool:
    path, root = Path(os.path.abspath(path)), Path(os.path.abspath(root))
    return path == root or root in path.parents


def _root_of(path: Path) -> Path:
    """The cache root ``path`` belongs to (one read-only warning per root)."""
    return next((r for r in (cache_dir(), loops_dir()) if _within(path, r)), path)


def _make_private(path: Path) -> None:
    """Create ``path`` and its missing parents, each with mode 0700."""
    missing = []
    while not os.path.lexists(path) and path != path.parent:
        missing.append(path)
        path = path.parent
    for d in reversed(missing):
        try:
            os.mkdir(d, 0o700)
        except FileExistsError:  # made by a concurrent process meanwhile
            pass


def _check_private(path: Path) -> None:
    """Raise :class:`CacheError` unless the directory ``path`` is owned by this user and
    not writable by group or others (code is loaded only from such a directory)."""
    st = os.stat(path)
    getuid = getattr(os, "getuid", None)
    if getuid is None:  # no POSIX owners (Windows): the user's profile is private
        return
    mode, uid = stat.S_IMODE(st.st_mode), getuid()
    env = _env_of(path)
    if st.st_uid != uid:
        raise CacheError(f"cache directory {path} is owned by uid {st.st_uid} (mode "
                         f"{mode:o}), not by this user (uid {uid}): roboctrl loads code "
                         f"only from a private directory; set {env} to a directory of yours")
    if mode & 0o022:
        who = " and ".join(w for w, bit in (("group", 0o020), ("others", 0o002)) if mode & bit)
        raise CacheError(f"cache directory {path} is writable by {who} (mode {mode:o}): "
                         f"roboctrl loads code only from a private directory; run "
                         f"`chmod 700 {path}` or set {env} to another directory")


def _open_dir(path: Path) -> bool | None:
    """Make the cache directory ``path`` ready: ``True`` (read and write), ``False``
    (read-only: its entries are read, new ones stay in memory), ``None`` (it does not
    exist and cannot be created). Raises :class:`CacheError` if it is not private; warns
    once per cache root when it cannot be written."""
    try:
        _make_private(path)
        if not os.path.isdir(path):
            raise NotADirectoryError(20, "not a directory", str(path))
    except OSError as exc:
        _read_only(path, exc, "cannot be created")
        return None
    _check_private(path)
    key = os.path.abspath(path)
    writable = _WRITABLE.get(key)
    if writable is None:
        try:
            fd, probe = tempfile.mkstemp(dir=path, prefix=".probe-", suffix=".tmp")
            os.close(fd)
            os.unlink(probe)
            writable = True
        except OSError as exc:
            _read_only(path, exc, "is read-only")
            writable = False
        _WRITABLE[key] = writable
    return writable


def _read_only(path: Path, exc: OSError, what: str) -> None:
    """Remember that ``path`` cannot be written; one warning per cache root."""
    _WRITABLE[os.path.abspath(path)] = False
    root = _root_of(path)
    _warn_once(("read-only", os.path.abspath(root)),
               f"the roboctrl cache {root} {what} ({exc.strerror or exc}): what it does "
               f"not hold is generated and compiled in memory, for this process only")


def _damaged(path: Any, what: str) -> None:
    _warn_once(("damaged", str(path)), f"the roboctrl cache entry {path} is damaged "
                                       f"({what}): it is built anew")


# ---------------------------------------------------------------------------------------
# generated modules
# ---------------------------------------------------------------------------------------
_HEADER = "# roboctrl generated module; sha256 of the rest: "
_MODULES: dict[str, types.ModuleType] = {}
_HASHES: dict[str, str] = {}


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _intact(path: Path) -> str | None:
    """The source stored in ``path``, or ``None`` when it is missing or damaged (its text
    does not match the hash of its first line; one warning)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        _damaged(path, f"unreadable: {exc}")
        return None
    first, _, body = text.partition("\n")
    if first != _HEADER + _digest(body):
        _damaged(path, "its text does not match the SHA-256 of its first line")
        return None
    return body


def _write(path: Path, source: str) -> None:
    """Write ``source`` (with its hash line) to ``path`` atomically: concurrent writers of
    the same module are harmless, and a reader never sees half a file."""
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
    source therefore needs). The file is written once (atomically); a damaged file (one
    warning), or one whose text differs from a given ``source`` text, is written anew,
    once; where the cache cannot be written, the module lives in memory only (for this
    process, one warning). Raises :class:`CacheError` if the cache directory is not
    private."""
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
    root = cache_dir()
    writable = _open_dir(root)
    path = root / f"{name}.py"
    text = source if isinstance(source, str) else None
    stored = None if writable is None else _intact(path)
    for attempt in (0, 1):
        if stored is None or (text is not None and stored != text):
            if text is None:
                text = source()
            if not writable:
                return _in_memory(name, text)
            try:
                _write(path, text)
            except OSError as exc:  # the directory turned read-only, or a full disk
                _read_only(root, exc, "cannot be written")
                return _in_memory(name, text)
            stored = text
        try:
            return _import(path, name, stored)
        except Exception:
            try:
                path.unlink(missing_ok=True)  # it does not import: write it anew, once
            except OSError:
                writable = False
            if attempt:
                raise
            stored = None


def load_generated(name: str, path: str | os.PathLike | None = None) -> types.ModuleType:
    """The generated module ``name`` of this process, or imported from ``path`` (default:
    its file in :func:`cache_dir`), e.g. when a model is unpickled in another process.

    Raises :class:`ImportError` when the file is missing or damaged, :class:`CacheError`
    when its directory is not private."""
    mod = _MODULES.get(name)
    if mod is not None:
        return mod
    with _LOAD:
        return _MODULES.get(name) or _load(name, path)


def _load(name, path):
    where = Path(path) if path else cache_dir() / f"{name}.py"
    if where.parent.is_dir():
        _check_private(where.parent)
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


# ---------------------------------------------------------------------------------------
# compiled kernels and loops (numba)
# ---------------------------------------------------------------------------------------
_SEAL = b"roboctrl sha256 "


def _seal(body: bytes) -> bytes:
    return _SEAL + hashlib.sha256(body).hexdigest().encode() + b"\n" + body


def _unseal(raw: bytes) -> bytes | None:
    """The content of a sealed file, or ``None`` when it does not match its hash."""
    first, _, body = raw.partition(b"\n")
    ok = first == _SEAL + hashlib.sha256(body).hexdigest().encode()
    return body if ok else None


def function_cache(py_func: Callable) -> Any:
    """The on-disk cache (in :func:`loops_dir`) of the module-level kernel ``py_func``.

    Returns ``None`` (no disk cache) where the function has no source file."""
    return _new_cache(py_func, None)


def keyed_function_cache(py_func: Callable, key: str) -> Any:
    """The on-disk cache of the closure ``py_func`` whose entries are named by ``key``.

    numba's own cache keys a closure by its cells, which differ from process to process;
    this keys it by a stable ``key`` instead. Returns ``None`` (no disk cache) where the
    function has no source file."""
    return _new_cache(py_func, key)


def _new_cache(py_func, key):
    if not os.path.isfile(inspect.getsourcefile(py_func) or ""):
        return None  # typed at a prompt, or in a generated module kept in memory
    return _numba_classes()(py_func, key)


@functools.cache
def _numba_classes():
    """numba's cache with roboctrl's location, checks and seals (numba is imported here,
    when a kernel is compiled, not with roboctrl)."""
    from numba.core import caching

    class Locator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
        """The entries of the functions of one source folder, in ``loops_dir()``."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            sub = "rc-" + self.get_suitable_cache_subpath(py_file)
            self._cache_path = str(loops_dir() / sub)

        def get_cache_path(self):
            return self._cache_path

        def ensure_cache_path(self):
            """Made and checked by the cache before each load and save."""

    class Impl(caching.CompileResultCacheImpl):
        def __init__(self, py_func):  # numba's, with the one locator above
            self._lineno = py_func.__code__.co_firstlineno
            path = inspect.getfile(py_func)
            self._locator = Locator(py_func, path)
            fullname = f"{os.path.splitext(os.path.basename(path))[0]}.{py_func.__qualname__}"
            self._filename_base = self.get_filename_base(fullname, getattr(sys, "abiflags", ""))

    class SealedFile(caching.IndexDataCacheFile):
        """numba's index and data files, each sealed by the SHA-256 of its content."""

        def _read(self, path):
            with open(path, "rb") as fh:
                body = _unseal(fh.read())
            if body is None:
                _damaged(path, "its content does not match its SHA-256")
            return body

        def _write(self, path, body):
            with self._open_for_write(path) as fh:  # write-then-rename
                fh.write(_seal(body))

        def _load_index(self):
            try:
                body = self._read(self._index_path)
            except FileNotFoundError:
                return {}
            if body is None:
                return {}
            try:
                stream = io.BytesIO(body)
                if pickle.load(stream) != self._version:
                    return {}
                stamp, overloads = pickle.loads(stream.read())
            except Exception as exc:
                _damaged(self._index_path, f"{type(exc).__name__}: {exc}")
                return {}
            return overloads if stamp == self._source_stamp else {}

        def _save_index(self, overloads):
            body = pickle.dumps(self._version, protocol=-1)
            self._write(self._index_path, body + self._dump((self._source_stamp, overloads)))

        def _load_data(self, name):
            body = self._read(self._data_path(name))
            return None if body is None else pickle.loads(body)

        def _save_data(self, name, data):
            self._write(self._data_path(name), self._dump(data))

    class Cache(caching.FunctionCache):
        _impl_class = Impl

        def __init__(self, py_func, key):
            self._key = key
            super().__init__(py_func)
            self._cache_file = SealedFile(self._cache_path, self._impl.filename_base,
                                          self._impl.locator.get_source_stamp())
            _open_dir(Path(self._cache_path))  # refused here, before numba compiles

        def _index_key(self, sig, codegen):
            if self._key is None:
                return super()._index_key(sig, codegen)
            code = hashlib.sha256(self._py_func.__code__.co_code).hexdigest()
            return (sig, codegen.magic_tuple(),
                    (code, hashlib.sha256(self._key.encode()).hexdigest()))

        def load_overload(self, sig, target_context):
            if _open_dir(Path(self._cache_path)) is None:
                return None
            try:
                return super().load_overload(sig, target_context)
            except Exception as exc:  # an entry that does not rebuild: compile anew
                _damaged(os.path.join(self._cache_path, self._impl.filename_base),
                         f"{type(exc).__name__}: {exc}")
                return None

        def save_overload(self, sig, data):
            if not _open_dir(Path(self._cache_path)):
                return
            try:
                super().save_overload(sig, data)
            except OSError as exc:  # the directory turned read-only, or a full disk
                _read_only(Path(self._cache_path), exc, "cannot be written")

    return Cache
