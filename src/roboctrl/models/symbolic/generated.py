"""The numeric model of a derivation: :class:`GeneratedModel` on the generated module,
and its compiled form (:meth:`GeneratedModel.kernel`).

The generated module (:mod:`.codegen`) holds numpy functions ``v_*`` (leading batch axes)
and scalar kernels ``k_*`` (``math`` only, writing a preallocated ``out``) of the terms;
the model calls the kernels for a single state and the numpy functions for batches, and
its compiled form compiles the same kernels (numba is imported then, not with the model):
their text, straight-line arithmetic, is translated to LLVM IR directly by
:func:`~roboctrl.models._straightline.compile_function` (a UR5 Coriolis matrix in about
half a second; numba's front end took seconds per function), with the same operations in
the same order as the interpreted kernels, a product and the sum it feeds contracted into
one fused multiply–add where the processor has them (``contract=True``: one rounding
instead of two, so the results agree with the interpreted kernels to rounding), and each
``math.sin``, ``math.cos`` compiled as one range reduction and two polynomials, shared by
the sine and cosine of an angle (``sincos=True``: within an ulp of the libm calls of the
interpreted kernels, in about half their time; the UR5's forward dynamics 4 % faster, its
M(q) 17 %). Each compiled kernel is cached on disk beside its loop, keyed by the module's text and the
translator's (:func:`_compiled`); a module kept in memory (an unwritable cache) is jitted
by numba instead.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..._cache import load_generated, source_hash
from ..._validate import check_finite
from ...errors import DimensionError, ParameterError
from ..base import ModelBase

if TYPE_CHECKING:
    from ...kernel import ModelKernel

__all__ = ["GeneratedModel"]


def _restore(name: str, path: str, values: tuple) -> GeneratedModel:
    """Unpickle a :class:`GeneratedModel` (e.g. in a dask worker): re-import its code."""
    return GeneratedModel(load_generated(name, path), values)


def _value(name: str, v) -> float:
    """One physical value: a finite real number, named in the error otherwise."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a finite number, got {v!r}") from None
    if not math.isfinite(x):
        raise ParameterError(f"{name}: expected a finite number, got {v!r}")
    return x


_KERNEL_NAMES = ("inertia", "coriolis_matrix", "gravity", "friction", "forward_kinematics",
                 "jacobian", "jacobian_dot", "regressor")


_NON_NEGATIVE = re.compile(r"^(m|I|Ixx|Iyy|Izz|fv)\d+$")


def _check_physical_values(names, vals) -> None:
    """Masses, principal inertias and damping non-negative; each link's tensor PSD."""
    bad = [f"{nm} = {v:g}" for nm, v in zip(names, vals) if _NON_NEGATIVE.match(nm) and v < 0]
    if bad:
        raise ParameterError(f"values: expected non-negative masses, inertias and damping, "
                             f"got {', '.join(bad)}")
    byname = dict(zip(names, vals))
    links = {nm[3:] for nm in names if re.match(r"^I(xx|yy|zz|xy|xz|yz)\d+$", nm)}
    for k in sorted(links):
        T = np.array([[byname.get(f"I{a}{b}{k}" if f"I{a}{b}{k}" in byname else f"I{b}{a}{k}",
                                  0.0) for b in "xyz"] for a in "xyz"])
        lam = np.linalg.eigvalsh(T)
        if lam[0] < -1e-12 * max(1.0, float(np.abs(lam).max())):
            raise ParameterError(f"values: expected a positive semi-definite inertia tensor of "
                                 f"link {k}, got {T.tolist()} with eigenvalues {lam.tolist()}")


@dataclass(frozen=True)
class GeneratedModel(ModelBase):
    """A model of the robot-model protocol running generated code (see :meth:`SymbolicModel.numeric`).

    Parameters
    ----------
    module : module
        The generated module (functions ``v_*`` batched numpy, ``k_*`` scalar kernels).
    values : tuple of float
        Values of the physical parameters, in the order of ``physical_parameter_names``.

    Every method accepts leading batch axes. ``parameters`` is the minimal coefficient
    vector :math:`a` (``parameter_names`` ``a1, a2, …`` then the friction ``fv``).
    """

    module: object = field(repr=False, compare=False)
    values: tuple = ()
    n: int = field(default=0, init=False, repr=False)
    joint_types: tuple = field(default=(), init=False, repr=False)
    structure: str = field(default="", init=False, repr=False)

    def __post_init__(self):
        meta = self.module.META
        object.__setattr__(self, "structure", meta["key"])
        names = meta["parameters"]
        vals = check_finite("values", np.asarray(self.values, dtype=float))
        if vals.shape != (len(names),):
            raise DimensionError(f"values: expected {len(names)} physical parameters "
                                 f"{list(names)}, got shape {vals.shape}")
        _check_physical_values(names, vals)
        object.__setattr__(self, "values", tuple(float(v) for v in vals))
        object.__setattr__(self, "n", len(meta["joint_types"]))
        object.__setattr__(self, "joint_types", tuple(meta["joint_types"]))

    def __reduce__(self):
        # by reference to the cached module file (a dask worker re-imports it)
        return _restore, (self.module.__name__, self.module.__file__, self.values)

    # -- parameters ----------------------------------------------------------------
    @property
    def p(self) -> np.ndarray:
        """The physical parameter vector (float64) passed to the generated numpy functions
        (the kernels take it followed by what ``k_coefficients`` computes from it,
        :meth:`compiled_kernels`)."""
        return np.array(self.values, dtype=float)

    @functools.cached_property
    def _kp(self) -> np.ndarray:
        """The kernels' parameter vector: the physical values, then the coefficients
        :math:`a` and the Newton–Euler terms' parameter-only quantities computed from them
        (once per parameter vector, not at every call)."""
        return _kernel_parameters(self.module, self.p)

    @property
    def physical_parameter_names(self) -> tuple[str, ...]:
        return tuple(self.module.META["parameters"])

    @property
    def physical_parameters(self) -> dict[str, float]:
        return dict(zip(self.physical_parameter_names, self.values))

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(self.module.META["coefficients"])

    @property
    def parameters(self) -> np.ndarray:
        """Minimal dynamic coefficients :math:`a`.

        :math:`Y a = M\\ddot q_r + S\\dot q_r + g + F_v \\dot q_r`.
        """
        return self.module.v_coefficients(self.p)

    @property
    def fv(self) -> np.ndarray:
        return self.module.v_friction(np.ones(self.n), self.p)

    @property
    def planar(self) -> bool:
        return bool(self.module.META["planar"])

    def with_parameters(self, **changes: float) -> GeneratedModel:
        """A copy with physical parameters changed by name, e.g. ``with_parameters(m2=1.5)``."""
        names = self.physical_parameter_names
        unknown = set(changes) - set(names)
        if unknown:
            raise ParameterError(
                f"with_parameters: unknown parameter(s) {sorted(unknown)}; expected some of "
                f"{list(names)} (zero entries of numeric data are structural: derive with "
                f"structural_zeros=False to vary them)")
        vals = dict(zip(names, self.values))
        vals.update({k: _value(k, v) for k, v in changes.items()})
        return GeneratedModel(self.module, tuple(vals[k] for k in names))

    def compiled_kernels(self) -> tuple[dict, np.ndarray]:
        """``(kernels, p)`` for the compiled fast path.

        ``kernels`` maps ``inertia(q, p, out)``, ``coriolis_matrix(q, dq, p, out)``,
        ``gravity(q, p, out)``, ``friction(dq, p, out)``, ``forward_kinematics(q, p, out)``,
        ``jacobian(q, p, out)``, ``jacobian_dot(q, dq, p, out)`` and
        ``regressor(q, dq, dqr, ddqr, p, out)`` to plain Python functions (scalar ``math``,
        array indexing, numba-jittable) that fill preallocated outputs; ``p`` is the float64
        vector of the physical parameters followed by what ``coefficients(p, out)`` computes
        from them: the coefficients :math:`a` (``len(parameter_names)`` of them), then the
        parameter-only quantities of the Newton–Euler terms of ``dynamics``
        (``META["hoisted_quantities"]`` of them). Build it with this method (it is an
        argument, so one compiled function serves every parameter set; the parameter-only
        terms are computed once per set, not at every call). Extra kernels: ``coriolis``,
        ``gravity_jacobian``, ``coefficients(p, out)``, ``pose``, ``geometric_jacobian``,
        ``dynamics(q, dq, p, out)`` (:math:`M` row-major in ``out[0:n*n]``, :math:`c + g` in
        ``out[n*n:n*n+n]``, the latter by Newton–Euler), ``inverse_dynamics(q, dq, ddq, p,
        out)`` (:math:`M\\ddot q + c + g` by Newton–Euler, no friction).
        """
        extra = ("coriolis", "gravity_jacobian", "coefficients", "pose", "geometric_jacobian",
                 "dynamics", "inverse_dynamics")
        kernels = {k: getattr(self.module, "k_" + k) for k in _KERNEL_NAMES + extra}
        return kernels, self._kp.copy()

    def kernel(self) -> ModelKernel:
        """The compiled form (:class:`~roboctrl.kernel.ModelKernel`): the generated scalar
        kernels ``k_*`` of :meth:`compiled_kernels`, compiled from their text on first use
        (module notes; one compilation per generated module, serving every parameter
        vector: ``p`` is :attr:`p` followed by what ``k_coefficients`` computes from it
        once, see :meth:`compiled_kernels`), and the
        forward dynamics (formulary §9)

        .. math:: M(q)\\ddot q = \\tau - S(q, \\dot q)\\dot q - g(q) - F_v\\dot q

        solved by an in-place :math:`LDL^T` factorisation of :math:`M` in its scratch ``w``
        (:func:`~roboctrl.kernel.cholesky_solve`). With ``share`` a feedback-linearising
        law on the same model has left :math:`M` in ``w[0:n*n]`` and
        :math:`S\\dot q + g` in ``w[n*n:n*n+n]``: only the friction and the solve remain;
        otherwise ``k_dynamics`` computes both in one call.

        >>> import numpy as np
        >>> from roboctrl.models.symbolic import planar
        >>> k = planar(1).numeric(l1=1.0, m1=2.0, dc1=0.5, I1=0.1, g0=9.81).kernel()
        >>> M = np.empty((1, 1))
        >>> _ = k.inertia(np.zeros(1), k.p, M)
        >>> M
        array([[0.6]])
        """
        return dataclasses.replace(_compiled(self.module), p=self._kp.copy())

    def _eval(self, name, shape, *args):
        """Generated function ``name``: the scalar kernel for one state, numpy for batches."""
        if all(a.ndim == 1 for a in args):
            out = np.empty(shape(self))
            getattr(self.module, "k_" + name)(*args, self._kp, out)
            return out
        return getattr(self.module, "v_" + name)(*args, self.p)

    # -- protocol --------------------------------------------------------------------
    def inertia(self, q: ArrayLike) -> np.ndarray:
        return self._eval("inertia", lambda s: (s.n, s.n), self._q(q))

    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        return self._eval("coriolis_matrix", lambda s: (s.n, s.n), self._q(q), self._q(dq, "dq"))

    def coriolis(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        return self._eval("coriolis", lambda s: (s.n,), self._q(q), self._q(dq, "dq"))

    def gravity(self, q: ArrayLike) -> np.ndarray:
        return self._eval("gravity", lambda s: (s.n,), self._q(q))

    def gravity_jacobian(self, q: ArrayLike) -> np.ndarray:
        """Exact :math:`\\partial g/\\partial q`, shape ``(..., n, n)``."""
        return self.module.v_gravity_jacobian(self._q(q), self.p)

    def friction(self, dq: ArrayLike) -> np.ndarray:
        return self.module.v_friction(self._q(dq, "dq"), self.p)

    def potential_energy(self, q: ArrayLike) -> np.ndarray:
        return self.module.v_potential_energy(self._q(q), self.p)

    def forward_kinematics(self, q: ArrayLike) -> np.ndarray:
        """Origin of the last DH frame: (x, y) for a planar chain, else (x, y, z)."""
        return self.module.v_forward_kinematics(self._q(q), self.p)

    def jacobian(self, q: ArrayLike) -> np.ndarray:
        return self.module.v_jacobian(self._q(q), self.p)

    def jacobian_dot(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        return self.module.v_jacobian_dot(self._q(q), self._q(dq, "dq"), self.p)

    def pose(self, q: ArrayLike) -> np.ndarray:
        """Homogeneous transform of the last DH frame in the base frame, shape ``(..., 4, 4)``."""
        return self.module.v_pose(self._q(q), self.p)

    def geometric_jacobian(self, q: ArrayLike) -> np.ndarray:
        """:math:`[v; \\omega] = J_g(q)\\dot q` in the base frame, shape ``(..., 6, n)``."""
        return self.module.v_geometric_jacobian(self._q(q), self.p)

    def regressor(self, q: ArrayLike, dq: ArrayLike, dq_r: ArrayLike,
                  ddq_r: ArrayLike) -> np.ndarray:
        return self.module.v_regressor(self._q(q), self._q(dq, "dq"), self._q(dq_r, "dq_r"),
                                       self._q(ddq_r, "ddq_r"), self.p)


def _kernel_parameters(module, p: np.ndarray) -> np.ndarray:
    """``p`` (the physical values) followed by what ``k_coefficients`` computes from it
    once for the kernels ``k_*`` (``META["hoisted"]`` is where it starts): the coefficients
    :math:`a(p)`, then the parameter-only quantities of the Newton–Euler terms."""
    a = np.empty(_hoisted_size(module.META))
    module.k_coefficients(p, a)
    return np.concatenate([p, a])


def _hoisted_size(meta) -> int:
    return len(meta["coefficients"]) + int(meta["hoisted_quantities"])


# ---------------------------------------------------------------------------------------
# compiled form (see roboctrl.kernel)
# ---------------------------------------------------------------------------------------
def _compiled(module):
    """The :class:`~roboctrl.kernel.ModelKernel` of a generated module (``p`` zero), built
    once per process and keyed by the module's source hash (not by parameter values) and
    by the translator that compiles it."""
    from ...kernel import kernel_key, memo

    key = kernel_key(_compiled, module.__name__, source_hash(module), _translator(module))
    return memo(key, lambda: _build(module, key))


def _translator(module) -> str:
    """How the kernels of ``module`` are compiled: through LLVM directly
    (:func:`~roboctrl.models._straightline.compile_function`, named by a hash of its
    module) when the generated text is on disk, else by numba's front end."""
    if not getattr(module, "__file__", ""):
        return "numba"
    from .. import _straightline

    return "llvm@" + _file_digest(_straightline.__file__)


@functools.cache
def _file_digest(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def _text_of(module) -> str | None:
    """The text of the generated module's file (its hash line, then the source), when it
    is still the source the module was imported from; ``None`` for a module kept in
    memory, or a file replaced or damaged since."""
    path = getattr(module, "__file__", "")
    try:
        text = Path(path).read_text(encoding="utf-8") if path else ""
    except (OSError, UnicodeDecodeError):
        return None
    body = text.partition("\n")[2]
    return text if hashlib.sha256(body.encode()).hexdigest() == source_hash(module) else None


def _build(module, key):
    """The kernel of a generated module: each ``k_*`` translated from its text to LLVM IR
    (compiled in a fraction of a second where numba's front end takes seconds per
    function), or jitted by numba when that text is not at hand (a module that lives in
    memory only, or whose file has changed since it was imported)."""
    from ...kernel import ModelKernel, fused_forward_dynamics, jit
    from .._straightline import compile_function

    meta = module.META
    n = len(meta["joint_types"])
    source = _text_of(module)
    names = _KERNEL_NAMES + ("dynamics", "inverse_dynamics")
    if source is not None:
        fns = {name: compile_function(source, "k_" + name, module=module, key=key,
                                      contract=True, sincos=True)
               for name in names}
    else:
        fns = {name: jit(getattr(module, "k_" + name), cache=False) for name in names}
    fd = fused_forward_dynamics(n, fns["dynamics"], fns["friction"])
    r = len(meta["coefficients"])
    return ModelKernel(n=n, p=np.zeros(len(meta["parameters"]) + _hoisted_size(meta)), key=key,
                       forward_dynamics=fd, regressor_columns=r, work=n * n + n,
                       task_dim=int(meta["task_dim"]), reuses_dynamics=True, **fns)
