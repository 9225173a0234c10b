"""A planar nR arm in closed form (any number of revolute joints in a vertical plane).

With absolute link angles :math:`\\varphi = Lq` (:math:`L` the lower-triangular matrix of
ones), link :math:`i` of length :math:`l_i`, mass :math:`m_i`, centre of mass at
:math:`d_i` along the link and barycentric inertia :math:`I_i`, the kinetic energy is
:math:`T = \\tfrac12\\dot\\varphi^T H(\\varphi)\\dot\\varphi` with

.. math::

    H_{jk} = A_{jk}\\cos(\\varphi_j - \\varphi_k),\\quad
    A_{jj} = \\alpha_j = I_j + m_j d_j^2 + l_j^2\\textstyle\\sum_{i>j} m_i,\\quad
    A_{jk} = l_{\\min(j,k)}\\,\\beta_{\\max(j,k)}\\ (j \\neq k),

    \\beta_j = m_j d_j + l_j\\textstyle\\sum_{i>j} m_i,\\qquad
    U_g = g_0 \\textstyle\\sum_j \\beta_j \\sin\\varphi_j .

Hence :math:`M = L^T H L`, the Christoffel matrix
:math:`S = L^T S_\\varphi L` with :math:`(S_\\varphi)_{jk} = A_{jk}\\sin(\\varphi_j -
\\varphi_k)\\dot\\varphi_k`, :math:`g = L^T g_0(\\beta_j\\cos\\varphi_j)_j`, and the dynamics
are linear in :math:`a = (\\alpha_1 \\dots \\alpha_n, \\beta_1 \\dots \\beta_n)` (plus the
viscous friction coefficients). For :math:`n = 2` this is the formulary's 2R
(:math:`a_1 = \\alpha_1 + \\alpha_2`, :math:`a_2 = l_1\\beta_2`, :math:`a_3 = \\alpha_2`,
:math:`a_4 = g_0\\beta_1`, :math:`a_5 = g_0\\beta_2`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, as_positive, check_finite
from ..errors import DimensionError, ParameterError
from .base import ModelBase, matvec
from .planar2r import replace_physical

if TYPE_CHECKING:
    from ..kernel import ModelKernel

__all__ = ["PlanarArm"]


def _tuple(name, x, n, *, strict):
    a = as_array(name, x)
    a = np.full(n, float(a)) if a.ndim == 0 else a
    return tuple(float(v) for v in as_positive(name, a, shape=(n,), strict=strict))


@dataclass(frozen=True)
class PlanarArm(ModelBase):
    """Closed-form planar arm with ``n = len(l)`` revolute joints, gravity :math:`g_0` along −y.

    Parameters
    ----------
    l : sequence of float
        Link lengths [m], positive; their number is the number of joints.
    m : float or sequence
        Link masses [kg], positive (default 1).
    dc : float or sequence, optional
        Distance of each centre of mass from its joint axis [m] (default: mid-link).
    I : float or sequence, optional
        Barycentric inertias [kg m²] (default: thin rods, :math:`m l^2/12`).
    g0 : float
        Gravity acceleration [m/s²] (0: horizontal arm).
    fv : float or sequence
        Viscous friction coefficients [N m s/rad].
    regress_friction : bool or None
        Whether the regressor carries the friction columns (default: when ``fv`` ≠ 0).

    Examples
    --------
    >>> arm = PlanarArm(l=(1.0, 1.0, 0.5))
    >>> arm.n, arm.forward_kinematics([0.0, 0.0, 0.0])
    (3, array([2.5, 0. ]))
    """

    l: tuple[float, ...] = (1.0, 1.0, 1.0)
    m: tuple[float, ...] | float = 1.0
    dc: tuple[float, ...] | float | None = None
    I: tuple[float, ...] | float | None = None
    g0: float = 9.81
    fv: tuple[float, ...] | float = 0.0
    regress_friction: bool | None = None
    n: int = field(default=0, init=False, repr=False)
    joint_types: tuple[str, ...] = field(default=(), init=False, repr=False)
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)
        lv = check_finite("l", as_array("l", self.l))
        if lv.ndim != 1 or lv.shape[0] < 1:
            raise DimensionError(f"l: expected a sequence of link lengths, got shape {lv.shape}")
        n = lv.shape[0]
        set_("l", _tuple("l", lv, n, strict=True))
        set_("m", _tuple("m", self.m, n, strict=True))
        set_("dc", _tuple("dc", [x / 2 for x in self.l] if self.dc is None else self.dc, n,
                          strict=False))
        I = [mi * li**2 / 12.0 for mi, li in zip(self.m, self.l)] if self.I is None else self.I
        set_("I", _tuple("I", I, n, strict=False))
        set_("fv", _tuple("fv", self.fv, n, strict=False))
        g0 = check_finite("g0", as_array("g0", self.g0))
        if g0.shape != () or g0 < 0:
            raise ParameterError(f"g0: expected a non-negative scalar, got {self.g0!r}")
        set_("g0", float(g0))
        if self.regress_friction is None:
            set_("regress_friction", bool(any(self.fv)))
        set_("n", n)
        set_("joint_types", ("R",) * n)
        al, be = self._alpha_beta()
        self._cache.update(L=np.tril(np.ones((n, n))), A=self._A(al, be), beta=be,
                           lv=np.asarray(self.l), fv=np.asarray(self.fv))
        bad = [i + 1 for i in range(n) if self.dc[i] > self.l[i]]
        if bad:
            raise ParameterError(
                f"dc: expected dc_i ≤ l_i (centre of mass on the link), got dc = {list(self.dc)} "
                f"with l = {list(self.l)} (links {bad})"
            )

    # -- parameters ----------------------------------------------------------------
    @property
    def _L(self) -> NDArray[np.float64]:
        return self._cache["L"]

    @property
    def coefficients(self) -> dict[str, float]:
        """:math:`\\alpha_j, \\beta_j` by name (``alpha1`` …, ``beta1`` …)."""
        al, be = self._alpha_beta()
        out = {f"alpha{j + 1}": float(al[j]) for j in range(self.n)}
        out.update({f"beta{j + 1}": float(be[j]) for j in range(self.n)})
        return out

    def _alpha_beta(self):
        m, l, d, In = (np.asarray(x) for x in (self.m, self.l, self.dc, self.I))
        outer = np.array([m[j + 1:].sum() for j in range(self.n)])
        return In + m * d**2 + l**2 * outer, m * d + l * outer

    @property
    def parameter_names(self) -> tuple[str, ...]:
        names = tuple(self.coefficients)
        return names + tuple(f"fv{j + 1}" for j in range(self.n)) if self.regress_friction else names

    @property
    def parameters(self) -> NDArray[np.float64]:
        a = list(self.coefficients.values())
        return np.array(a + list(self.fv) if self.regress_friction else a)

    def with_parameters(self, **changes: Any) -> PlanarArm:
        """A copy with physical parameters changed, e.g. ``arm.with_parameters(m=(2, 1, 1))``."""
        return replace_physical(self, changes)

    # -- the terms, linear in (alpha, beta) -------------------------------------------
    def _A(self, alpha, beta) -> NDArray[np.float64]:
        n, l = self.n, np.asarray(self.l)
        j, k = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        A = l[np.minimum(j, k)] * beta[np.maximum(j, k)]
        A[j == k] = alpha
        return A

    def _phi(self, q):
        return np.cumsum(q, axis=-1)

    def _H(self, q, A):
        phi = self._phi(q)
        return A * np.cos(phi[..., :, None] - phi[..., None, :])

    def _S_phi(self, q, dq, A):
        phi, dphi = self._phi(q), self._phi(dq)
        return A * np.sin(phi[..., :, None] - phi[..., None, :]) * dphi[..., None, :]

    def _sandwich(self, X):
        L = self._L
        return L.T @ X @ L

    def inertia(self, q: ArrayLike) -> NDArray[np.float64]:
        """:math:`M = L^T H(\\varphi) L`."""
        q = self._q(q)
        return self._sandwich(self._H(q, self._cache["A"]))

    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        """Christoffel matrix :math:`S = L^T S_\\varphi L`.

        :math:`(S_\\varphi)_{jk} = A_{jk}\\sin(\\varphi_j-\\varphi_k)\\dot\\varphi_k`.
        """
        q, dq = self._q(q), self._q(dq, "dq")
        return self._sandwich(self._S_phi(q, dq, self._cache["A"]))

    def coriolis(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        """:math:`c = L^T c_\\varphi` with
        :math:`(c_\\varphi)_j = \\sum_k A_{jk}\\sin(\\varphi_j - \\varphi_k)\\dot\\varphi_k^2`."""
        q, dq = self._q(q), self._q(dq, "dq")
        phi, dphi = self._phi(q), self._phi(dq)
        s = np.sin(phi[..., :, None] - phi[..., None, :])
        return matvec(self._L.T, matvec(self._cache["A"] * s, dphi**2))
    def _gravity(self, q, beta):
        return matvec(self._L.T, self.g0 * beta * np.cos(self._phi(q)))

    def gravity(self, q: ArrayLike) -> NDArray[np.float64]:
        """:math:`g = L^T g_0(\\beta_j\\cos\\varphi_j)_j`."""
        return self._gravity(self._q(q), self._cache["beta"])

    def gravity_jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """Exact :math:`\\partial g/\\partial q = -L^T\\operatorname{diag}(g_0\\beta_j
        \\sin\\varphi_j)\\,L` (symmetric: the Hessian of :math:`U_g`), shape ``(..., n, n)``."""
        q = self._q(q)
        d = self.g0 * self._cache["beta"] * np.sin(self._phi(q))
        L = self._L
        return -np.einsum("ji,...j,jk->...ik", L, d, L)

    def potential_energy(self, q: ArrayLike) -> NDArray[np.float64]:
        """:math:`U_g = g_0\\sum_j\\beta_j\\sin\\varphi_j`."""
        q = self._q(q)
        return self.g0 * np.sum(self._alpha_beta()[1] * np.sin(self._phi(q)), axis=-1)

    def friction(self, dq: ArrayLike) -> NDArray[np.float64]:
        return self._cache["fv"] * self._q(dq, "dq")

    def regressor(
        self, q: ArrayLike, dq: ArrayLike, dq_r: ArrayLike, ddq_r: ArrayLike
    ) -> NDArray[np.float64]:
        """:math:`Y` with :math:`Ya = M\\ddot q_r + S\\dot q_r + g\\ (+F_v\\dot q_r)`.

        Shape ``(..., n, 2n)`` (``(..., n, 3n)`` with friction columns).

        Column :math:`k` is the left side evaluated with the unit parameter vector
        :math:`e_k` (the terms are linear in :math:`\\alpha, \\beta`).
        """
        q, dq = self._q(q), self._q(dq, "dq")
        dqr, ddqr = self._q(dq_r, "dq_r"), self._q(ddq_r, "ddq_r")
        shape = np.broadcast_shapes(q.shape, dq.shape, dqr.shape, ddqr.shape)
        n, cols = self.n, []
        for k in range(2 * n):
            unit = np.zeros(2 * n)
            unit[k] = 1.0
            al, be = unit[:n], unit[n:]
            A = self._A(al, be)
            M = self._sandwich(self._H(q, A))
            S = self._sandwich(self._S_phi(q, dq, A))
            col = matvec(M, ddqr) + matvec(S, dqr) + self._gravity(q, be)
            cols.append(np.broadcast_to(col, shape))
        if self.regress_friction:
            for k in range(n):
                col = np.zeros(shape)
                col[..., k] = np.broadcast_to(dqr, shape)[..., k]
                cols.append(col)
        return np.stack(cols, -1)

    # -- kinematics ----------------------------------------------------------------
    def forward_kinematics(self, q: ArrayLike) -> NDArray[np.float64]:
        """:math:`p = \\sum_j l_j(\\cos\\varphi_j, \\sin\\varphi_j)`."""
        phi = self._phi(self._q(q))
        l = np.asarray(self.l)
        return np.stack([np.sum(l * np.cos(phi), -1), np.sum(l * np.sin(phi), -1)], -1)

    def link_points(self, q: ArrayLike) -> NDArray[np.float64]:
        """Base, joint and tip positions, shape ``(..., n + 1, 2)``."""
        phi = self._phi(self._q(q))
        l = np.asarray(self.l)
        pts = np.cumsum(np.stack([l * np.cos(phi), l * np.sin(phi)], -1), axis=-2)
        return np.concatenate([np.zeros(pts.shape[:-2] + (1, 2)), pts], -2)

    def _lengths_to(self, k) -> NDArray[np.float64]:
        if not isinstance(k, int | np.integer) or not 1 <= k <= self.n:
            raise ParameterError(f"k: expected a link index in 1 … {self.n}, got {k!r}")
        lk = np.asarray(self.l).copy()
        lk[k:] = 0.0
        return lk

    def point_position(self, q: ArrayLike, k: int) -> NDArray[np.float64]:
        """Position of the distal end of link ``k`` (1 … n; ``k = n`` is the tip), shape ``(..., 2)``."""
        phi, l = self._phi(self._q(q)), self._lengths_to(k)
        return np.stack([np.sum(l * np.cos(phi), -1), np.sum(l * np.sin(phi), -1)], -1)

    def point_jacobian(self, q: ArrayLike, k: int) -> NDArray[np.float64]:
        """Jacobian of :meth:`point_position` (columns beyond ``k`` are zero), shape ``(..., 2, n)``."""
        phi, l = self._phi(self._q(q)), self._lengths_to(k)
        return np.stack([-l * np.sin(phi), l * np.cos(phi)], -2) @ self._L

    def point_jacobian_dot(self, q: ArrayLike, dq: ArrayLike, k: int) -> NDArray[np.float64]:
        """Time derivative of :meth:`point_jacobian`, shape ``(..., 2, n)``."""
        phi, dphi = self._phi(self._q(q)), self._phi(self._q(dq, "dq"))
        l = self._lengths_to(k)
        return np.stack([-l * dphi * np.cos(phi), -l * dphi * np.sin(phi)], -2) @ self._L

    def orientation(self, q: ArrayLike) -> NDArray[np.float64]:
        """End-effector angle :math:`\\varphi_n = \\sum_i q_i`, shape ``(...)``."""
        return np.sum(self._q(q), axis=-1)

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """:math:`J = [\\,l_j(-\\sin\\varphi_j, \\cos\\varphi_j)\\,]_j\\,L`, shape ``(..., 2, n)``."""
        phi = self._phi(self._q(q))
        l = np.asarray(self.l)
        Jphi = np.stack([-l * np.sin(phi), l * np.cos(phi)], -2)
        return Jphi @ self._L

    def jacobian_dot(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        """:math:`\\dot J = [\\,-l_j\\dot\\varphi_j(\\cos\\varphi_j, \\sin\\varphi_j)\\,]_j\\,L`."""
        phi, dphi = self._phi(self._q(q)), self._phi(self._q(dq, "dq"))
        l = np.asarray(self.l)
        dJphi = np.stack([-l * dphi * np.cos(phi), -l * dphi * np.sin(phi)], -2)
        return dJphi @ self._L

    @property
    def task_dim(self) -> int:
        return 2

    # -- compiled form ---------------------------------------------------------------
    def kernel(self) -> ModelKernel:
        """The compiled form (:class:`~roboctrl.kernel.ModelKernel`, no regressor kernel),
        with the parameter vector ``p = (g_0, l_1 … l_n, β_1 … β_n, f_{v1} … f_{vn}, A)``
        (``A`` the n×n matrix of the module notes, row-major).

        The kernels are the formulas of the methods on one state: :math:`M = L^THL` and
        :math:`S = L^TS_\\varphi L` as double suffix sums of :math:`H`, :math:`S_\\varphi`
        (in place), :math:`g` as a suffix sum, and the forward dynamics by an in-place
        :math:`LDL^T` solve (:func:`roboctrl.kernel.cholesky_solve`).

        >>> import numpy as np
        >>> k = PlanarArm(l=(1.0, 1.0)).kernel()
        >>> g = np.empty(2)
        >>> k.gravity(np.zeros(2), k.p, g)
        >>> g
        array([19.62 ,  4.905])
        """
        c = self._cache
        p = np.concatenate([[self.g0], c["lv"], c["beta"], c["fv"], c["A"].ravel()])
        return dataclasses.replace(_compiled(self.n), p=p)


@functools.cache
def _compiled(n: int):
    """The kernels of a planar arm of n joints (n a compile-time constant), jitted on first
    use; ``p`` as in :meth:`PlanarArm.kernel`. The absolute angles are the running sums
    :math:`\\varphi_j = \\sum_{i \\le j} q_i` (as ``numpy.cumsum``)."""
    from ..kernel import ModelKernel, cholesky_solve, jit, kernel_key, matrix_view

    L0, B0, F0, A0 = 1, 1 + n, 1 + 2 * n, 1 + 3 * n  # offsets of l, β, f_v, A in p
    NN = n * n
    chol, view = cholesky_solve(), matrix_view()

    def suffix2(X):
        """X[a, b] ← Σ_{j ≥ a, k ≥ b} X[j, k]: the sandwich LᵀXL, in place."""
        for j in range(n):
            for k in range(n - 2, -1, -1):
                X[j, k] += X[j, k + 1]
        for k in range(n):
            for j in range(n - 2, -1, -1):
                X[j, k] += X[j + 1, k]

    suffix2 = jit(suffix2, cache=False)

    def inertia(q, p, M):
        """H_jk = A_jk cos(φ_j − φ_k) (symmetric), then M = LᵀHL."""
        pj = 0.0
        for j in range(n):
            pj += q[j]
            pk = 0.0
            for k in range(j):
                pk += q[k]
                M[j, k] = p[A0 + j * n + k] * math.cos(pj - pk)
                M[k, j] = M[j, k]
            M[j, j] = p[A0 + j * n + j]
        suffix2(M)

    def coriolis_matrix(q, dq, p, S):
        """(S_φ)_jk = A_jk sin(φ_j − φ_k) φ̇_k, then S = LᵀS_φL."""
        pj = 0.0
        for j in range(n):
            pj += q[j]
            pk, vk = 0.0, 0.0
            for k in range(n):
                pk += q[k]
                vk += dq[k]
                S[j, k] = p[A0 + j * n + k] * math.sin(pj - pk) * vk
        suffix2(S)

    def gravity(q, p, g):
        """g = Lᵀ g_0(β_j cos φ_j)_j (a suffix sum)."""
        phi = 0.0
        for j in range(n):
            phi += q[j]
            g[j] = p[0] * p[B0 + j] * math.cos(phi)
        for j in range(n - 2, -1, -1):
            g[j] += g[j + 1]

    def friction(dq, p, f):
        for j in range(n):
            f[j] = p[F0 + j] * dq[j]

    def forward_kinematics(q, p, x):
        """p = Σ_j l_j (cos φ_j, sin φ_j)."""
        phi, px, py = 0.0, 0.0, 0.0
        for j in range(n):
            phi += q[j]
            px += p[L0 + j] * math.cos(phi)
            py += p[L0 + j] * math.sin(phi)
        x[0] = px
        x[1] = py

    def jacobian(q, p, J):
        """J = [l_j(−sin φ_j, cos φ_j)]_j L (suffix sums over the links)."""
        phi = 0.0
        for j in range(n):
            phi += q[j]
            J[0, j] = -p[L0 + j] * math.sin(phi)
            J[1, j] = p[L0 + j] * math.cos(phi)
        for j in range(n - 2, -1, -1):
            J[0, j] += J[0, j + 1]
            J[1, j] += J[1, j + 1]

    def jacobian_dot(q, dq, p, Jd):
        """J̇ = [−l_j φ̇_j(cos φ_j, sin φ_j)]_j L."""
        phi, dphi = 0.0, 0.0
        for j in range(n):
            phi += q[j]
            dphi += dq[j]
            Jd[0, j] = -p[L0 + j] * dphi * math.cos(phi)
            Jd[1, j] = -p[L0 + j] * dphi * math.sin(phi)
        for j in range(n - 2, -1, -1):
            Jd[0, j] += Jd[0, j + 1]
            Jd[1, j] += Jd[1, j + 1]

    fns = {f.__name__: jit(f, cache=False) for f in (
        inertia, coriolis_matrix, gravity, friction, forward_kinematics, jacobian,
        jacobian_dot)}
    inertia_, coriolis_, gravity_ = fns["inertia"], fns["coriolis_matrix"], fns["gravity"]

    def forward_dynamics(q, dq, tau, p, ddq, w, share):
        """M q̈ = τ − (S q̇ + g + F_v q̇), M and S in ``w[0:n*n]``, g in ``w[n*n:]``; with
        ``share`` M and S q̇ + g are the law's, already there."""
        M = view(w, 0, n, n)
        if share:
            for i in range(n):
                ddq[i] = tau[i] - (w[NN + i] + p[F0 + i] * dq[i])
            chol(w, 0, n, ddq)
            return
        coriolis_(q, dq, p, M)
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += M[i, j] * dq[j]
            ddq[i] = acc
        gravity_(q, p, w[NN:NN + n])
        for i in range(n):
            ddq[i] = tau[i] - ((ddq[i] + w[NN + i]) + p[F0 + i] * dq[i])
        inertia_(q, p, M)
        chol(w, 0, n, ddq)

    return ModelKernel(n=n, p=np.zeros(1 + 3 * n + NN), key=kernel_key(_compiled, n),
                       task_dim=2, work=NN + n, reuses_dynamics=True,
                       forward_dynamics=jit(forward_dynamics, cache=False), **fns)
