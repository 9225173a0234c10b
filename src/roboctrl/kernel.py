"""The kernel protocol: how a model, a law or a reference offers its compiled form.

Every built-in part keeps its readable numpy method (the reference path) and, in the same
module, a *kernel*: a numba-compiled function on plain float64 arrays that writes into
preallocated outputs. :func:`roboctrl.simulate` fuses the kernels of the robot and of the
law (which holds its reference and its nominal model) with RK4 into one compiled loop
(:mod:`roboctrl.simulation.loop`); a part without a kernel runs on the numpy path, and the
result says which part and why (``result.backend_reason``).

A part opts in with one method:

``model.kernel() -> ModelKernel``
    the model's functions with the fixed signatures of :class:`ModelKernel`, and its
    constant parameter vector ``p``.
``reference.kernel() -> ReferenceKernel``
    ``fn(t, P, out)`` writes :math:`(r, \\dot r, \\ddot r)` of its ``n`` coordinates into
    ``out[0:n], out[n:2n], out[2n:3n]`` (and :math:`\\dddot r` into ``out[3n:4n]`` when
    its ``order`` is 3).
``law.kernel(n) -> LawKernel``
    ``fn(t, q, dq, z, P, u, dz, w)`` writes the command ``u`` (n,) and the derivative of
    the law's state ``dz`` (state_size,) at ``(t, q, dq, z)``; ``w`` is scratch of
    ``work`` floats, owned by the caller (the kernel allocates nothing), filled with NaN
    when a run (a batch member) starts, so a kernel may keep values between its calls
    there (e.g. the reference at the last stage time: RK4's stages 2 and 3 share it).

``P`` is the part's parameter row: the named arrays of ``params`` (gains, set-points,
coefficients — each with optional leading batch axes and its declared ``tails`` shape)
flattened one after the other, in order; :class:`Params` gives the offsets a kernel reads
them at. A part that cannot compile in its present configuration raises
:class:`NoKernel` with the reason. Kernels built by a factory (a closure over other
parts' kernels and integer constants) carry a stable ``key`` from :func:`kernel_key`, from
which the loop's on-disk cache entry is named; see ``docs/extending.md`` for a law written
by a user.
"""

from __future__ import annotations

import functools
import hashlib
import math
import sys
import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import NoKernel

__all__ = ["NoKernel", "Params", "ModelKernel", "ReferenceKernel", "LawKernel", "LaneForm",
           "jit", "kernel_key", "cached_jit", "memo", "entry", "signatures", "matvec_add", "cholesky_solve",
           "fused_forward_dynamics", "matrix_view"]


# Kernels allocate nothing, so they are compiled without reference counting
# (``_nrt=False``): a call then costs no atomic increments on its array arguments, which
# otherwise dominate a 2-joint step.
_JIT_OPTIONS = dict(error_model="numpy", _nrt=False)


def jit(fn: Callable | None = None, *, cache: bool = True, **options: Any) -> Any:
    """``numba.njit`` with the options of every kernel (no NRT, numpy error model), and
    ``options`` (e.g. ``inline="always"``).

    Module-level kernels are cached on disk (``cache=True``), in roboctrl's private and
    checked cache (:func:`roboctrl._cache.function_cache`: a damaged or read-only entry is
    a warning and a compilation, never a crash); closures made by a factory pass
    ``cache=False`` (they are compiled into, and cached with, the loop that calls them)."""
    from numba import njit

    if fn is None:
        return functools.partial(jit, cache=cache, **options)
    if not cache:
        _unique_name(fn)
    disp = njit(**_JIT_OPTIONS, **options)(fn)
    if cache:
        from ._cache import function_cache

        disk = function_cache(fn)
        if disk is not None:
            disp._cache = disk
    return disp


def _unique_name(fn):
    """Give a closure a name no other process gives (its symbol in machine code).

    numba names a function's code by its qualified name and a per-process counter, and
    the code of the kernels a cached loop calls is stored with the loop as weak symbols:
    two loops cached by different processes can hold different closures under one name,
    and loaded into one process the second would call the first's. A random suffix
    keeps the names apart (the cache entries are named by kernel keys, not by them)."""
    import uuid

    fn.__qualname__ = f"{fn.__qualname__}_{uuid.uuid4().hex}"


_NO_FILE = "@nofile"


@functools.cache
def _file_hash(path: str) -> str:
    try:
        with open(path, "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()[:16]
    except OSError:
        return _NO_FILE[1:]


def kernel_key(factory: Callable, *parts: Any) -> str:
    """A stable identity of a kernel made by ``factory`` from ``parts``.

    It names the factory's module and qualified name with a hash of that module's source
    file, and the keys (or ``repr``) of the parts: two processes building the same kernel
    get the same key, and a changed source gives a new one (so a stale cache entry is never
    loaded)."""
    # a module that is not importable by its name (run by runpy, or loaded by spec without
    # sys.modules) cannot be found again by a later process: no file, so no disk cache
    mod = sys.modules.get(factory.__module__)
    path = getattr(mod, "__file__", None) or ""
    inner = ",".join(p.key if hasattr(p, "key") else repr(p) for p in parts)
    # this module's helpers (matvec_add, …) are compiled into every kernel: its hash too
    return (f"{factory.__module__}.{factory.__qualname__}@{_file_hash(path)}"
            f"+{_file_hash(__file__)}({inner})")


def cached_jit(fn: Callable, key: str, *, nogil: bool = True, signature: Any = None,
               options: dict[str, Any] | None = None) -> Any:
    """Compile the closure ``fn`` (a loop over other kernels) with an on-disk cache entry
    named by ``key``.

    numba's own cache keys a closure by the pickled values of its cells, which for compiled
    functions differ from process to process, so it never hits; this keys it by the stable
    ``key`` of :func:`kernel_key` instead. An empty key, or one with a part not defined in
    a module file (typed in a notebook: its source has no stable hash), disables the disk
    cache for that loop. With a ``signature`` the loop is compiled for it alone (its
    function-typed arguments then take any kernel of that signature); ``options`` are
    further compilation options (e.g. those of another dispatcher, see :func:`entry`)."""
    from numba import njit

    if key:  # the loop's own symbol: one name per key, the same in every process
        fn.__qualname__ = f"{fn.__qualname__}_{hashlib.sha256(key.encode()).hexdigest()[:20]}"
    opts = {"nogil": nogil, **_JIT_OPTIONS, **(options or {})}
    disp = njit(**opts)(fn)
    if key and _NO_FILE not in key:
        from ._cache import keyed_function_cache

        cache = keyed_function_cache(fn, key)
        if cache is not None:
            disp._cache = cache
    if signature is not None:
        disp.compile(signature)
        disp.disable_compile()
    return disp


def signatures() -> dict[str, Any]:
    """The numba signatures of the kernel protocol, for loops that call kernels through
    function pointers (one compiled loop for every law and plant of the protocol):
    ``"law"`` (``fn(t, q, dq, z, P, u, dz, w)``), ``"forward_dynamics"`` (``(q, dq, tau, p,
    ddq, w, share)``), ``"reference"`` (``fn(t, P, out)``), the lane loop's
    ``"reference_window"`` (:func:`roboctrl.simulation.lanes.reference_window`) and
    ``"lane_reduce"`` (its reduction of a summarised run), the
    sampler's ``"measure"`` and
    ``"actuate"`` (:class:`~roboctrl.simulation.hardware.SamplerKernel`), each with its function type
    (``"…_fn"``), and the array types ``"a1"``, ``"a2"``, ``"a3"`` (C-contiguous float64 of
    1–3 dimensions) and ``"i1"`` (int64)."""
    return memo("roboctrl.kernel.signatures", _signatures)


def _signatures():
    from numba import types as T

    a1, a2, a3 = T.float64[::1], T.float64[:, ::1], T.float64[:, :, ::1]
    sig = {"law": T.void(T.float64, a1, a1, a1, a1, a1, a1, a1),
           "forward_dynamics": T.void(a1, a1, a1, a1, a1, a1, T.boolean),
           "reference": T.void(T.float64, a1, a1),
           "reference_window": T.void(a1, T.int64, T.int64, T.float64, T.float64, a1, a1),
           "lane_reduce": T.void(a1, a1, a1, a2, T.int64, T.int64, T.float64, T.float64,
                                 T.float64, T.boolean),
           "measure": T.void(T.int64, a1, a1, a1, a1, a1, a1, a1, a1),
           "actuate": T.void(T.int64, a1, a1, a1, a1, a1, a1)}
    sig.update({f"{k}_fn": T.FunctionType(v) for k, v in list(sig.items())})
    sig.update(a1=a1, a2=a2, a3=a3, i1=T.int64[::1])
    return sig


def entry(fn: Any, key: str) -> Any:
    """The compiled kernel ``fn`` as an entry point a loop calls through a pointer: a
    module-level kernel is itself (cached on disk by numba); a closure made by a factory is
    recompiled with its options under an on-disk cache entry named by its stable ``key``
    (:func:`cached_jit`), once per process. Called inside a loop, a closure is compiled
    into the loop's own entry; called through a pointer, it needs one of its own."""
    from numba.core.caching import NullCache

    py = getattr(fn, "py_func", None)
    if py is None or (py.__closure__ is None
                      and not isinstance(getattr(fn, "_cache", None), (NullCache, type(None)))):
        return fn

    def build():
        options = {k: v for k, v in fn.targetoptions.items() if k not in ("nopython", "inline")}
        return cached_jit(_copy(py), key, options=options)

    if key:
        return memo(f"entry:{key}", build)
    made = _KEYLESS.get(fn)  # no key (a user's kernel): one entry per compiled function
    if made is None:
        made = _KEYLESS[fn] = build()
    return made


_KEYLESS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def pointer(fn: Any, kind: str) -> Any:
    """The compiled ``fn`` as a first-class function of the protocol signature ``kind``
    (:func:`signatures`) whose machine address and numba type are made once: a call of a
    loop compiled with that function type takes ≈ 8 µs with it, ≈ 62 µs with the
    dispatcher itself (whose two symbol lookups and type are made at every call). The loop
    then calls it through its C entry point, a few ns more per call than a dispatcher's
    own: for a function called rarely (the lane loop's window of reference samples), not
    for the kernels the member loop calls at every stage. ``fn`` stays alive with it."""
    made = _POINTERS.get((fn, kind))
    if made is None:
        with _lock_of(("pointer", kind)):
            made = _POINTERS.get((fn, kind))
            if made is None:
                made = _POINTERS[(fn, kind)] = _pointer_class()(fn, signatures()[kind])
    return made


_POINTERS: dict[tuple[Any, str], Any] = {}


@functools.cache
def _pointer_class():
    from numba import types
    from numba.core.types.function_type import WrapperAddressProtocol
    from numba.experimental.function_type import _get_wrapper_address
    from numba.extending import typeof_impl

    class Pointer(WrapperAddressProtocol):
        __slots__ = ("fn", "sig", "address", "type")

        def __init__(self, fn, sig):
            self.fn, self.sig = fn, sig
            self.address = _get_wrapper_address(fn, sig)
            self.type = types.FunctionType(sig)

        def __wrapper_address__(self):
            return self.address

        def signature(self):
            return self.sig

    @typeof_impl.register(Pointer)
    def _typeof_pointer(val, c):  # its type made once (numba's own makes it at every call)
        return val.type

    return Pointer


def _copy(py: Callable) -> Callable:
    """A copy of the function ``py`` (same code, globals and cells) under its factory's
    name, without the per-process suffix of :func:`_unique_name`: :func:`cached_jit` names
    the copy's cache entry and symbol by its key, the same in every process, and leaves
    ``py`` (and its own dispatcher) as they are."""
    import re
    import types

    f = types.FunctionType(py.__code__, py.__globals__, py.__name__, py.__defaults__,
                           py.__closure__)
    f.__qualname__ = re.sub(r"_[0-9a-f]{32}$", "", py.__qualname__)
    f.__module__ = py.__module__
    f.__kwdefaults__ = py.__kwdefaults__
    return f


_MEMO: dict[str, Any] = {}


def memo(key: str, build: Callable[[], Any]) -> Any:
    """``build()`` once per process for ``key`` (a :func:`kernel_key`), also when threads
    ask for it at once."""
    value = _MEMO.get(key)
    if value is None:
        with _lock_of(key):
            value = _MEMO.get(key)
            if value is None:
                value = _MEMO[key] = build()
    return value


_LOCKS: dict[Any, threading.RLock] = {}
_LOCKS_GUARD = threading.Lock()


def _lock_of(key: Any) -> threading.RLock:
    """The lock of one key of :func:`memo` or :func:`pointer` (one per key: a build never
    waits for another key's)."""
    with _LOCKS_GUARD:
        lock = _LOCKS.get(key)
        if lock is None:
            lock = _LOCKS[key] = threading.RLock()
    return lock


def _matvec_add(A, off, x, n, out):
    """``out += A x`` with the n×n matrix ``A`` stored row-major at ``A[off:off+n*n]``."""
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += A[off + i * n + j] * x[j]
        out[i] += acc


def matvec_add() -> Any:
    """The compiled :func:`_matvec_add` (the one matrix–vector product of the law kernels)."""
    return memo("roboctrl.kernel.matvec_add", lambda: jit(_matvec_add))


def _cholesky_solve(A, off, n, b):
    """``b ← A⁻¹ b`` for the symmetric positive definite n×n matrix ``A`` stored row-major
    at ``A[off:off+n*n]``, by an in-place factorisation :math:`A = LDL^T` (``L`` unit lower
    triangular, ``D`` diagonal), then the solves :math:`Ly = b`, :math:`L^Tx = D^{-1}y`.

    Only the lower triangle of ``A`` is read. ``L`` overwrites it below the diagonal, the
    diagonal holds :math:`1/D_{jj}`, and the upper triangle holds
    :math:`L_{jk}D_{kk}` (row ``k``, column ``j``, :math:`k < j`). That is one division
    per column, no square root, and products in the solves: the factorisation is a chain
    of dependent operations, and for n = 6 this chain is half as long as Cholesky's
    (a square root and a division per column, a division per entry). The leading
    blocks of ``A`` must be nonsingular (true of a positive definite matrix, which is all
    this solves for); a singular one gives NaN or infinity in ``b``, never an exception."""
    for j in range(n):
        d = A[off + j * n + j]
        for k in range(j):
            d -= A[off + j * n + k] * A[off + k * n + j]  # L_jk (L_jk D_kk)
        r = 1.0 / d
        A[off + j * n + j] = r
        for i in range(j + 1, n):
            s = A[off + i * n + j]
            for k in range(j):
                s -= A[off + i * n + k] * A[off + k * n + j]
            A[off + j * n + i] = s  # L_ij D_jj
            A[off + i * n + j] = s * r
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= A[off + i * n + k] * b[k]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i] * A[off + i * n + i]
        for k in range(i + 1, n):
            s -= A[off + k * n + i] * b[k]
        b[i] = s


def cholesky_solve() -> Any:
    """The compiled :func:`_cholesky_solve` (the forward dynamics of the n-joint models):
    the square-root-free Cholesky factorisation :math:`LDL^T` and its solves."""
    return memo("roboctrl.kernel.cholesky_solve", lambda: jit(_cholesky_solve))


def fused_forward_dynamics(n: int, dynamics: Any, friction: Any) -> Any:
    """``forward_dynamics(q, dq, tau, p, out, w, share)`` of a model with a fused
    ``dynamics(q, dq, p, w)`` kernel (:class:`ModelKernel`):

    .. math:: M(q)\\ddot q = \\tau - h(q, \\dot q) - F_v\\dot q,\\qquad h = S(q,\\dot q)\\dot q + g(q),

    with :math:`M` in ``w[0:n*n]`` and :math:`h` in ``w[n*n:n*n+n]`` — left there by a law
    on the same model at the same state when ``share`` is true, else written by
    ``dynamics`` — solved in place by :func:`cholesky_solve` (:math:`LDL^T`)."""
    chol = cholesky_solve()
    NN = n * n

    def forward_dynamics(q, dq, tau, p, out, w, share):
        if not share:
            dynamics(q, dq, p, w)
        friction(dq, p, out)
        for i in range(n):
            out[i] = tau[i] - w[NN + i] - out[i]
        chol(w, 0, n, out)

    return jit(forward_dynamics, cache=False)


def matrix_view() -> Any:
    """The compiled ``view(w, off, rows, cols)``: the C-ordered (rows, cols) matrix stored
    at ``w[off:off+rows*cols]`` of the flat scratch ``w``, as a 2-D view for the model
    kernels. ``w[a:b].reshape(…)`` gives the same view, but numba implements it with a call
    into its C helper and error checks, ≈ 90 ns a view: twice the cost of a 2R member step
    of feedback linearisation, which takes two views per stage."""
    return memo("roboctrl.kernel.matrix_view", _build_matrix_view)


def _build_matrix_view():
    from numba.core import types
    from numba.core.imputils import impl_ret_borrowed
    from numba.extending import intrinsic
    from numba.np.arrayobj import make_array, populate_array

    @intrinsic
    def view(typingctx, w, off, rows, cols):
        ret_t = types.Array(w.dtype, 2, "C")
        sig = ret_t(w, types.intp, types.intp, types.intp)

        def codegen(context, builder, sig, args):
            a, o, r, c = args
            ary = make_array(sig.args[0])(context, builder, a)
            ret = make_array(ret_t)(context, builder)
            item = context.get_constant(types.intp, context.get_abi_sizeof(
                context.get_data_type(sig.args[0].dtype)))
            populate_array(ret, data=builder.gep(ary.data, [o], inbounds=True), shape=[r, c],
                           strides=[builder.mul(c, item), item], itemsize=item,
                           meminfo=ary.meminfo, parent=ary.parent)
            return impl_ret_borrowed(context, builder, ret_t, ret._getvalue())

        return sig, codegen

    return view


@dataclass(frozen=True)
class Params:
    """Named parameter arrays of a part, flattened into one row ``P`` per batch member.

    ``arrays`` maps a name to an array whose trailing axes have the shape ``tails[name]``
    (the leading ones are batch axes); :meth:`offset` is where a name starts in ``P``.

    >>> p = Params.of(Kp=(np.eye(2), (2, 2)), q_d=([0.3, 0.1], (2,)))
    >>> p.size, p.offset("q_d")
    (6, 4)
    >>> p.rows(()).tolist()
    [[1.0, 0.0, 0.0, 1.0, 0.3, 0.1]]
    """

    names: tuple[str, ...] = ()
    arrays: tuple[NDArray[np.float64], ...] = ()
    tails: tuple[tuple[int, ...], ...] = ()

    @classmethod
    def of(cls, **items: tuple[ArrayLike, tuple[int, ...]]) -> Params:
        names, arrays, tails = [], [], []
        for name, (value, tail) in items.items():
            a = np.asarray(value, dtype=float)
            if a.shape[a.ndim - len(tail):] != tuple(tail):
                raise ValueError(f"{name}: expected trailing shape {tail}, got {a.shape}")
            names.append(name)
            arrays.append(a)
            tails.append(tuple(tail))
        return cls(tuple(names), tuple(arrays), tuple(tails))

    def __add__(self, other: Params) -> Params:
        clash = set(self.names) & set(other.names)
        if clash:
            raise ValueError(f"parameter names used twice: {sorted(clash)}")
        return Params(self.names + other.names, self.arrays + other.arrays,
                      self.tails + other.tails)

    def prefixed(self, prefix: str) -> Params:
        return Params(tuple(prefix + n for n in self.names), self.arrays, self.tails)

    @property
    def size(self) -> int:
        return int(sum(math.prod(t) for t in self.tails))

    def offset(self, name: str) -> int:
        off = 0
        for n, t in zip(self.names, self.tails):
            if n == name:
                return off
            off += math.prod(t)
        raise KeyError(name)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return np.broadcast_shapes(*(a.shape[: a.ndim - len(t)]
                                     for a, t in zip(self.arrays, self.tails)))

    def rows(self, batch: tuple[int, ...]) -> NDArray[np.float64]:
        """``P`` for every member of ``batch``: shape ``(prod(batch), size)``, C order."""
        B = math.prod(batch)
        out = np.empty((B, max(self.size, 1)))
        off = 0
        for a, t in zip(self.arrays, self.tails):
            k = math.prod(t)
            out[:, off: off + k] = np.broadcast_to(a, batch + t).reshape(B, k)
            off += k
        return out


@dataclass(frozen=True)
class ModelKernel:
    """The compiled form of a robot model (see the module notes).

    Signatures (``p`` the constant parameter vector, outputs last)::

        inertia(q, p, M)                 coriolis_matrix(q, dq, p, S)
        gravity(q, p, g)                 friction(dq, p, f)
        regressor(q, dq, dqr, ddqr, p, Y)           (None: no regressor kernel)
        forward_kinematics(q, p, x)      jacobian(q, p, J)      jacobian_dot(q, dq, p, Jd)
        forward_dynamics(q, dq, tau, p, ddq, w, share)
        dynamics(q, dq, p, w)                       (None: no fused kernel)
        inverse_dynamics(q, dq, ddq, p, tau)        (None: none; without friction)

    ``dynamics`` writes :math:`M(q)` row-major into ``w[0:n*n]`` and
    :math:`S(q,\\dot q)\\dot q + g(q)` into ``w[n*n:n*n+n]`` in one call (the model's
    sines, cosines and common terms computed once; a law that needs no :math:`S` matrix
    uses it). ``forward_dynamics`` solves :math:`M\\ddot q = \\tau - S\\dot q - g - F_v\\dot q` with
    ``work`` floats of scratch ``w``; with ``share`` true a law on the same model at the
    same state has left :math:`M` in ``w[0:n*n]`` (row-major) and :math:`S\\dot q + g` in
    ``w[n*n:n*n+n]`` (see :attr:`LawKernel.leaves_dynamics`), which the model may reuse.
    ``structure`` names what one compiled loop can serve (same structure, any ``p``);
    ``task_dim`` is the length of ``forward_kinematics``' output.
    """

    n: int
    p: NDArray[np.float64]
    key: str
    inertia: Any
    coriolis_matrix: Any
    gravity: Any
    friction: Any
    forward_dynamics: Any
    forward_kinematics: Any = None
    jacobian: Any = None
    jacobian_dot: Any = None
    regressor: Any = None
    dynamics: Any = None
    #: :math:`\\tau = M\\ddot q + S\\dot q + g` in one pass (generated models: Newton–Euler)
    inverse_dynamics: Any = None
    regressor_columns: int = 0
    work: int = 0
    task_dim: int = 0
    #: True when ``forward_dynamics`` reuses a law's M, S q̇ + g (generated models)
    reuses_dynamics: bool = False
    #: True for the closed-form 2R (``p`` starts with a1 … a5, fv1, fv2): the lane loop's
    #: scalar 2R body applies
    lane: bool = False


@dataclass(frozen=True)
class ReferenceKernel:
    """The compiled form of a reference: ``fn(t, P, out)`` (see the module notes) writes
    the derivatives of orders 0 … ``order`` (2, or 3 with the jerk in
    ``out[3n:4n]``) of its ``n`` coordinates."""

    n: int
    fn: Any
    key: str
    params: Params = field(default_factory=Params)
    order: int = 2


@dataclass(frozen=True)
class LawKernel:
    """The compiled form of a law: ``fn(t, q, dq, z, P, u, dz, w)`` (see the module notes).

    ``params`` are the law's named arrays (with its reference's, prefixed ``reference.``)
    in the order the kernel reads them; ``state_size`` the length of ``z``; ``work`` the
    scratch floats it needs. ``nominal`` is the nominal model's kernel, if the law has
    one; ``leaves_dynamics`` says the kernel leaves :math:`M(q)` and
    :math:`S(q,\\dot q)\\dot q + g(q)` of that model in ``w`` (see
    :attr:`ModelKernel.forward_dynamics`). ``lane`` is the law's form in the 2R lane loop
    (:mod:`roboctrl.simulation.lanes`), or ``None``.
    """

    fn: Any
    key: str
    params: Params
    state_size: int = 0
    work: int = 0
    nominal: ModelKernel | None = None
    leaves_dynamics: bool = False
    lane: Any = None
    #: the law's kernel for a run whose plant does not reuse what this one leaves in ``w``
    #: (cheaper: e.g. one inverse-dynamics pass instead of M and S q̇ + g), or None; it
    #: takes the same ``params``, ``work`` and ``state_size`` as this one
    alone: LawKernel | None = None


@dataclass(frozen=True)
class LaneForm:
    """A 2R joint-space law as the lane loop (:mod:`roboctrl.simulation.lanes`) runs it.

    ``kind`` is one of ``"pd"`` (:math:`u = K_P(v_1 - q) - K_D\\dot q + v_2`),
    ``"pd+g"`` (the same plus :math:`\\hat g(q)` of ``nominal``), ``"pid"``,
    ``"feedback_linearization"`` and ``"paden_panja"``; ``Kp``, ``Kd``, ``K3`` (the
    integral gain) are (…, 2, 2) and ``v1``, ``v2`` (…, 2) arrays with the law's batch
    axes; ``nominal`` the nominal 2R's ``(a1 … a5, fv1, fv2)``; ``reference`` the
    (unbatched) reference of the tracking laws.
    """

    kind: str
    Kp: Any
    Kd: Any
    K3: Any = None
    v1: Any = None
    v2: Any = None
    nominal: Any = None
    reference: ReferenceKernel | None = None
