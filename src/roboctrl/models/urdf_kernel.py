"""The compiled form of a URDF robot: generated rigid-body code, checked against Pinocchio.

:meth:`URDFRobot.kernel() <roboctrl.models.URDFRobot.kernel>` turns the robot's kinematic
tree (1-DoF revolute and prismatic joints with fixed placements and axes) into straight-line
scalar code — every loop over joints unrolled, the constants of the tree (placements, axes,
the end-effector offset) folded in, zero parameters dropped — written once to the
generated-code cache (:func:`roboctrl._cache.generated_module`) and compiled through LLVM
by :func:`~roboctrl.models._straightline.compile_function` (numba's own front end would
take ~20 s for a 6-joint Coriolis matrix; this takes ~0.5 s), a product and the sum it
feeds fused into one multiply–add (``contract=True``: the compiled functions agree with
the generated Python to rounding, not bit for bit). Each revolute joint's sine
and cosine come from one range reduction and two polynomials (:func:`sincos`, within an
ulp of libm, half the time of the two libm calls). The algorithms, in world coordinates
at the world origin (spatial vectors :math:`[v; \\omega]`, linear part first, as in
Pinocchio), for joint :math:`j` with parent
:math:`\\lambda(j)`, world axis :math:`a_j` through the point :math:`o_j` and motion
subspace :math:`s_j = [o_j \\times a_j; a_j]` (revolute) or :math:`[a_j; 0]` (prismatic):

.. math::

    V_j = V_{\\lambda(j)} + s_j\\dot q_j, \\qquad \\dot s_j = V_{\\lambda(j)} \\times s_j,
    \\qquad I_c^{(j)} = \\textstyle\\sum_{l \\in \\nu(j)} I_l ,

with :math:`\\nu(j)` the subtree of :math:`j` and :math:`I_l` the spatial inertia of body
:math:`l` at the world origin (mass :math:`m`, first moment :math:`h = m c`, rotational
inertia :math:`\\bar I` about the origin: :math:`I[v; \\omega] = [m v - h \\times \\omega;
h \\times v + \\bar I\\omega]`).

- Composite-rigid-body algorithm: :math:`M_{ij} = s_i^T I_c^{(j)} s_j` for :math:`i` an
  ancestor of :math:`j` (or :math:`j` itself), plus the rotor armature on the diagonal
  (Featherstone, *Rigid Body Dynamics Algorithms*, 2008, §6.2).
- Christoffel-consistent Coriolis matrix (Echeandia & Wensing, "Numerical methods to
  compute the Coriolis matrix and Christoffel symbols for rigid-body systems", JCND 2021):
  :math:`C = \\sum_l J_l^T [I_l \\dot J_l + B_l J_l]`,
  :math:`B_l = \\tfrac12[\\dot I_l + (I_l V_l)\\bar\\times^*]` with
  :math:`\\dot I_l = V_l\\times^* I_l - I_l V_l\\times` and
  :math:`(f\\bar\\times^*)\\,s = s\\times^* f`. Summed over subtrees, with
  :math:`F_j = I_c^{(j)}s_j`, :math:`D_j = \\dot I_c^{(j)} s_j`,
  :math:`E_j = s_j \\times^* \\textstyle\\sum_{l\\in\\nu(j)} I_l V_l`:

  .. math::

      C_{ij} = s_i^T\\bigl[I_c^{(j)}\\dot s_j + \\tfrac12(D_j + E_j)\\bigr]
      \\ (i \\preceq j), \\qquad
      C_{ij} = F_i^T \\dot s_j + \\tfrac12 (D_i - E_i)^T s_j \\ (j \\prec i),

  so that :math:`\\dot M = C + C^T` and :math:`C(q, v)w = C(q, w)v` (Pinocchio's
  ``computeCoriolisMatrix``, the Christoffel factorisation of the model protocol).
- Generalized gravity :math:`g_j = -s_j^T [m_c^{(j)} g_0;\\ h_c^{(j)} \\times g_0]`, and the
  bias :math:`C\\dot q + g` by the recursive Newton–Euler algorithm (Featherstone §5.3)
  with the base accelerating at :math:`-g_0`.
- The end-effector point :math:`p_e`, its Jacobian (columns :math:`a_k \\times (p_e - o_k)`
  or :math:`a_k` over the support of its joint) and :math:`\\dot J`.
- The two-velocity regressor of Pinocchio's inertial parameters (:meth:`_Terms.regressor`).

The generated module depends on the structure only: the parameter vector ``p`` (10
inertial parameters per body in Pinocchio's order, the damping, the armature, the gravity)
is an argument, so one compiled loop serves every parameter set with the same zero pattern.
When the kernel is first built (the first compiled run of the robot), the generated
functions — run as plain Python, the text the compiled code is translated from — are
compared with Pinocchio at seeded random states (:func:`check`); when they disagree, or
the tree is beyond :data:`MAX_JOINTS`, :class:`~roboctrl.kernel.NoKernel` says why and the
robot runs on the numpy path (Pinocchio), which stays the reference.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._cache import generated_module, source_hash
from ..errors import NoKernel
from ._straightline import SINCOS_NAMES, sincos, sincos_text

if TYPE_CHECKING:
    from ..kernel import ModelKernel
    from .urdf import URDFRobot

__all__ = ["MAX_JOINTS", "RTOL", "Tree", "tree_of", "parameter_vector", "module_source",
           "module_of", "evaluate", "check", "model_kernel", "sincos"]

#: version of the generated module's layout (part of its name)
_VERSION = "1"
#: the largest tree given a generated kernel (its code grows as n²)
MAX_JOINTS = 16
#: relative tolerance of the agreement with Pinocchio (:func:`check`)
RTOL = 1e-9


# ---------------------------------------------------------------------------------------
# the tree
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Tree:
    """The structure of a URDF robot's kinematic tree, the constants of its generated code.

    ``parents[j]`` is the joint carrying joint ``j`` (``-1``: the base); ``kinds[j]`` is
    ``"R"`` or ``"P"``; ``axes[j]`` the unit axis and ``rotations[j]``, ``translations[j]``
    the placement of joint ``j`` in its parent's frame; ``frame_joint``, ``frame_offset``
    the joint carrying the end-effector frame and the frame's origin in it; ``task_dims``
    the world coordinates of the task vector; ``zeros[k]`` says that ``p[k]`` is zero (the
    term is left out of the code); ``friction_columns``, ``armature_columns`` whether the
    regressor carries the damping and armature columns (``URDFRobot.parameters``).
    """

    parents: tuple[int, ...]
    kinds: tuple[str, ...]
    axes: tuple[tuple[float, ...], ...]
    rotations: tuple[tuple[tuple[float, ...], ...], ...]
    translations: tuple[tuple[float, ...], ...]
    frame_joint: int
    frame_offset: tuple[float, ...]
    task_dims: tuple[int, ...]
    zeros: tuple[bool, ...]
    friction_columns: bool = False
    armature_columns: bool = False

    @property
    def n(self) -> int:
        return len(self.kinds)

    @property
    def regressor_columns(self) -> int:
        return self.n * (10 + self.friction_columns + self.armature_columns)

    def support(self, j: int) -> list[int]:
        """The joints from the base to ``j`` (``j`` included), in increasing order."""
        out = []
        while j >= 0:
            out.append(j)
            j = self.parents[j]
        return out[::-1]


def _snap(x: float) -> float:
    """A constant of a placement: within 4 ulp of 0 or ±1 it is that number (a URDF's
    ``rpy="1.5707963267948966 0 0"`` is a quarter turn), otherwise itself."""
    for v in (0.0, 1.0, -1.0):
        if abs(x - v) <= 4 * np.finfo(float).eps:
            return v
    return float(x)


def _joint_axis(jm) -> tuple[float, ...]:
    name = jm.shortname().replace("JointModel", "")
    if name in ("RX", "RY", "RZ", "PX", "PY", "PZ"):
        return tuple(float(name[1] == c) for c in "XYZ")
    axis = np.asarray(jm.extract().axis, dtype=float)
    return tuple(_snap(v) for v in axis / np.linalg.norm(axis))


def parameter_vector(robot: URDFRobot) -> np.ndarray:
    """``p`` of the generated kernel: Pinocchio's 10 inertial parameters per body, the
    damping, the armature and the gravity vector (``10 n + 2 n + 3`` floats)."""
    return np.concatenate([robot.inertial_parameters, np.asarray(robot.fv, float),
                           np.asarray(robot.armature, float), robot.gravity_vector])


def tree_of(robot: URDFRobot) -> Tree:
    """The :class:`Tree` of a URDF robot (its Pinocchio model), with the zero pattern of
    its parameter vector."""
    m = robot._model
    parents, axes, rots, trans = [], [], [], []
    for j in range(1, m.njoints):
        if m.joints[j].idx_v != j - 1:  # pragma: no cover - 1-DoF joints in tree order
            raise NoKernel(f"the URDF robot {robot.source} numbers its velocities out of "
                           f"joint order: it runs on Pinocchio")
        parents.append(int(m.parents[j]) - 1)
        axes.append(_joint_axis(m.joints[j]))
        X = m.jointPlacements[j]
        rots.append(tuple(tuple(_snap(v) for v in row) for row in np.asarray(X.rotation)))
        trans.append(tuple(_snap(v) for v in np.asarray(X.translation)))
    frame = m.frames[robot._fid]
    p = parameter_vector(robot)
    parent = getattr(frame, "parentJoint", None)  # Pinocchio ≥ 3; before: frame.parent
    parent = frame.parent if parent is None else parent
    return Tree(tuple(parents), tuple(robot.joint_types), tuple(axes), tuple(rots),
                tuple(trans), int(parent) - 1,
                tuple(_snap(v) for v in np.asarray(frame.placement.translation)),
                tuple(robot.task_dims), tuple(bool(v == 0.0) for v in p),
                robot.regress_friction, robot._has_armature)


# ---------------------------------------------------------------------------------------
# scalars: numbers, or names in the generated code with constants folded
# ---------------------------------------------------------------------------------------
def _const(x) -> bool:
    return not isinstance(x, _Sym)


def _is(x, v) -> bool:
    return _const(x) and x == v


def _text(x) -> str:
    if isinstance(x, _Sym):
        return x.text if x.atom else f"({x.text})"
    x = float(x)
    return repr(x) if x >= 0 else f"({x!r})"


class _Sym:
    """A value of the generated code: an atom (a name, ``q[0]``) or an expression; the
    arithmetic folds the constants 0, 1 and -1 and evaluates constant operands."""

    __slots__ = ("text", "atom")

    def __init__(self, text: str, atom: bool = False):
        self.text, self.atom = text, atom

    def __add__(self, o):
        return _add(self, o)

    def __radd__(self, o):
        return _add(o, self)

    def __sub__(self, o):
        return _add(self, _neg(o))

    def __rsub__(self, o):
        return _add(o, _neg(self))

    def __mul__(self, o):
        return _mul(self, o)

    def __rmul__(self, o):
        return _mul(o, self)

    def __neg__(self):
        return _neg(self)


def _add(a, b):
    if _is(a, 0):
        return b
    if _is(b, 0):
        return a
    if _const(a) and _const(b):
        return float(a) + float(b)
    return _Sym(f"{_text(a)} + {_text(b)}")


def _mul(a, b):
    if _is(a, 0) or _is(b, 0):
        return 0.0
    if _is(a, 1):
        return b
    if _is(b, 1):
        return a
    if _is(a, -1):
        return _neg(b)
    if _is(b, -1):
        return _neg(a)
    if _const(a) and _const(b):
        return float(a) * float(b)
    return _Sym(f"{_text(a)} * {_text(b)}")


def _neg(a):
    if _const(a):
        return -float(a)
    return _Sym(f"-{_text(a)}")


class _Numbers:
    """Evaluate the algorithms on numbers (a reference for the generated code)."""

    def let(self, x):
        return float(x)

    sincos = staticmethod(sincos)


class _Code:
    """Record the algorithms as lines of code, one temporary per bound value."""

    def __init__(self):
        self.lines: list[str] = []
        self.count = 0

    def let(self, x):
        if _const(x) or x.atom:
            return x
        name = self.name()
        self.lines.append(f"    {name} = {x.text}")
        return _Sym(name, True)

    def name(self) -> str:
        self.count += 1
        return f"t{self.count - 1}"

    def sincos(self, x):
        names = {k: self.name() for k in SINCOS_NAMES}
        text = sincos_text(_text(x), names)
        self.lines += ["    " + line for line in text.splitlines()]
        return _Sym(names["s"], True), _Sym(names["c"], True)


# -- small linear algebra on lists of scalars ---------------------------------------------
def _dot(a, b):
    acc = 0.0
    for x, y in zip(a, b):
        acc = acc + x * y
    return acc


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _matvec(A, x):
    return [_dot(row, x) for row in A]


def _matmul(A, B):
    return [[_dot(A[i], [B[k][j] for k in range(3)]) for j in range(3)] for i in range(3)]


def _lets(ctx, xs):
    return [ctx.let(x) for x in xs]


def _motion_cross(x, y):
    """:math:`x \\times y` of two motions :math:`[v; \\omega]`."""
    v, w, vy, wy = x[:3], x[3:], y[:3], y[3:]
    return [a + b for a, b in zip(_cross(w, vy), _cross(v, wy))] + _cross(w, wy)


def _force_cross(x, f):
    """:math:`x \\times^* f` of a motion :math:`x = [v; \\omega]` and a force
    :math:`f = [f_l; n]`."""
    v, w, fl, n = x[:3], x[3:], f[:3], f[3:]
    return _cross(w, fl) + [a + b for a, b in zip(_cross(v, fl), _cross(w, n))]


_SYM6 = ((0, 1, 2), (1, 3, 4), (2, 4, 5))  # (xx, xy, xz, yy, yz, zz) as a 3×3


def _sym_matvec(S, x):
    return [_dot([S[k] for k in _SYM6[i]], x) for i in range(3)]


def _inertia_times(I, x):
    """:math:`I x` of a spatial inertia ``I = (m, h, Ibar)`` (``Ibar`` as 6 entries)."""
    m, h, Ib = I
    v, w = x[:3], x[3:]
    return ([m * a - b for a, b in zip(v, _cross(h, w))]
            + [a + b for a, b in zip(_cross(h, v), _sym_matvec(Ib, w))])


def _add_all(ctx, parts):
    return _lets(ctx, [sum(xs, 0.0) for xs in zip(*parts)])


# ---------------------------------------------------------------------------------------
# the algorithms, on numbers or code
# ---------------------------------------------------------------------------------------
class _Terms:
    """The quantities of the module notes for one state, computed on demand (each once)."""

    def __init__(self, ctx, tree: Tree, q, dq, p, dqr=None, ddqr=None):
        self.ctx, self.tree, self.q, self.dq, self.p = ctx, tree, q, dq, p
        self.dqr, self.ddqr = dqr, ddqr
        self._memo: dict[str, Any] = {}

    def _get(self, name, make):
        if name not in self._memo:
            self._memo[name] = make()
        return self._memo[name]

    def par(self, k):
        return self.p[k]

    # kinematics --------------------------------------------------------------------
    @property
    def frames(self):
        """Per joint: world rotation ``R``, origin ``o``, axis ``a`` and ``s``."""
        return self._get("frames", self._frames)

    def _frames(self):
        ctx, T = self.ctx, self.tree
        out = []
        for j in range(T.n):
            pj = T.parents[j]
            if pj < 0:
                Rp, op = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [0.0] * 3
            else:
                Rp, op, _, _ = out[pj]
            A = [_lets(ctx, row) for row in _matmul(Rp, T.rotations[j])]
            o = _lets(ctx, [x + y for x, y in zip(op, _matvec(Rp, T.translations[j]))])
            axis = T.axes[j]
            a = _lets(ctx, _matvec(A, axis))
            if T.kinds[j] == "R":
                s, c = ctx.sincos(self.q[j])
                R = [_lets(ctx, row) for row in _matmul(A, _rotation(ctx, axis, c, s))]
                out.append((R, o, a, _lets(ctx, _cross(o, a)) + a))
            else:
                o = _lets(ctx, [x + y * self.q[j] for x, y in zip(o, a)])
                out.append((A, o, a, a + [0.0, 0.0, 0.0]))
        return out

    @property
    def twists(self):
        """Per joint: :math:`V_j` and :math:`\\dot s_j = V_{\\lambda(j)} \\times s_j`."""
        return self._get("twists", self._twists)

    def _twists(self):
        ctx, T = self.ctx, self.tree
        V, sdot = [], []
        for j in range(T.n):
            s = self.frames[j][3]
            Vp = [0.0] * 6 if T.parents[j] < 0 else V[T.parents[j]]
            sdot.append(_lets(ctx, _motion_cross(Vp, s)))
            V.append(_lets(ctx, [a + b * self.dq[j] for a, b in zip(Vp, s)]))
        return V, sdot

    # inertias --------------------------------------------------------------------------
    def body(self, j, full=True):
        """Spatial inertia of body ``j`` at the world origin: ``(m, h, Ibar)`` (``Ibar``
        only when ``full``), or None for a massless body."""
        return self._get(f"body{j}{full}", lambda: self._body(j, full))

    def _body(self, j, full):
        ctx = self.ctx
        th = [self.par(10 * j + k) for k in range(10)]
        if all(_is(x, 0) for x in th):
            return None
        R, o, _, _ = self.frames[j]
        m = th[0]
        r = _lets(ctx, _matvec(R, th[1:4]))
        h = _lets(ctx, [m * x + y for x, y in zip(o, r)])
        if not full:
            return m, h, None
        xx, xy, yy, xz, yz, zz = th[4:]
        Io = [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]
        RI = [_lets(ctx, row) for row in _matmul(R, Io)]
        rot = [_dot(RI[a], R[b]) for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))]
        # about the world origin: + m(|o|²1 - o oᵀ) + 2(o·r)1 - o rᵀ - r oᵀ, with h = m o + r
        diag = _dot(o, [x + y for x, y in zip(h, r)])
        Ib = []
        for k, (a, b) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
            shift = -(o[a] * h[b]) - r[a] * o[b]
            Ib.append(rot[k] + (shift + diag if a == b else shift))
        return m, h, _lets(ctx, Ib)

    def composite(self, full=True):
        """Per joint: the subtree's spatial inertia ``(m, h, Ibar)``."""
        return self._get(f"composite{full}", lambda: self._composite(full))

    def _composite(self, full):
        T = self.tree
        parts = [[] for _ in range(T.n)]
        for j in range(T.n - 1, -1, -1):
            b = self.body(j, full)
            items = ([b] if b is not None else []) + parts[j]
            parts[j] = self._sum_inertias(items, full)
            if T.parents[j] >= 0 and parts[j] is not None:
                parts[T.parents[j]].append(parts[j])
        return parts

    def _sum_inertias(self, items, full):
        if not items:
            return None
        ctx = self.ctx
        m = ctx.let(sum((i[0] for i in items), 0.0))
        h = _add_all(ctx, [i[1] for i in items])
        Ib = _add_all(ctx, [i[2] for i in items]) if full else None
        return m, h, Ib

    @property
    def crb_forces(self):
        """Per joint: :math:`F_j = I_c^{(j)} s_j` (zero for a massless subtree)."""
        return self._get("F", lambda: [
            [0.0] * 6 if Ic is None else _lets(self.ctx, _inertia_times(Ic, fr[3]))
            for Ic, fr in zip(self.composite(), self.frames)])

    # outputs ---------------------------------------------------------------------------
    def inertia(self):
        T, F = self.tree, self.crb_forces
        n, arm = T.n, 10 * T.n + T.n
        M = [[0.0] * n for _ in range(n)]
        for j in range(n):
            for i in T.support(j):
                M[i][j] = M[j][i] = self.ctx.let(_dot(self.frames[i][3], F[j]))
            M[j][j] = self.ctx.let(M[j][j] + self.par(arm + j))
        return M

    def gravity_force(self):
        """Per joint: the gravity wrench :math:`[m_c g_0; h_c\\times g_0]` of the subtree."""
        g0 = [self.par(12 * self.tree.n + k) for k in range(3)]
        return [None if Ic is None else (Ic[0], Ic[1], g0) for Ic in self.composite(False)]

    def gravity(self):
        out = []
        for j, wrench in enumerate(self.gravity_force()):
            if wrench is None:
                out.append(0.0)
                continue
            m, h, g0 = wrench
            f = [m * x for x in g0] + _cross(h, g0)
            out.append(self.ctx.let(-_dot(self.frames[j][3], f)))
        return out

    def bias(self):
        """:math:`C\\dot q + g` by Newton–Euler (base acceleration :math:`-g_0`)."""
        ctx, T = self.ctx, self.tree
        V, sdot = self.twists
        g0 = [self.par(12 * T.n + k) for k in range(3)]
        acc, W = [], [[] for _ in range(T.n)]
        for j in range(T.n):
            ap = [-x for x in g0] + [0.0] * 3 if T.parents[j] < 0 else acc[T.parents[j]]
            acc.append(_lets(ctx, [a + b * self.dq[j] for a, b in zip(ap, sdot[j])]))
        for j in range(T.n - 1, -1, -1):
            b = self.body(j)
            if b is not None:
                f = _lets(ctx, _inertia_times(b, V[j]))
                W[j].append([x + y for x, y in zip(_inertia_times(b, acc[j]),
                                                    _force_cross(V[j], f))])
            W[j] = _add_all(ctx, W[j]) if W[j] else None
            if W[j] is not None and T.parents[j] >= 0:
                W[T.parents[j]].append(W[j])
        return [0.0 if w is None else ctx.let(_dot(fr[3], w)) for w, fr in zip(W, self.frames)]

    def coriolis_matrix(self):
        """The Christoffel :math:`C(q, \\dot q)` (module notes)."""
        ctx, T = self.ctx, self.tree
        n = T.n
        V, sdot = self.twists
        F, Ic = self.crb_forces, self.composite()
        # per body: the rate of its rotational inertia and its momentum I_l V_l (the rate of
        # its first moment h is the linear momentum: ḣ = m v + ω × h)
        rates = [[] for _ in range(n)]
        for j in range(n - 1, -1, -1):
            b = self.body(j)
            if b is not None:
                m, h, Ib = b
                v, w = V[j][:3], V[j][3:]
                hv = _dot(h, v)
                wI = _skew_times_sym(w, Ib)
                Ibdot = []
                for a, c in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)):
                    e = wI[a][c] + wI[c][a] - v[a] * h[c] - h[a] * v[c]
                    Ibdot.append(e + 2.0 * hv if a == c else e)
                rates[j].append((Ibdot, _inertia_times(b, V[j])))
            if rates[j]:
                Id = _add_all(ctx, [r[0] for r in rates[j]])
                Fc = _add_all(ctx, [r[1] for r in rates[j]])
                rates[j] = (Id, Fc)
                if T.parents[j] >= 0:
                    rates[T.parents[j]].append(rates[j])
            else:
                rates[j] = None
        C = [[0.0] * n for _ in range(n)]
        for j in range(n):
            if rates[j] is None:
                continue
            Id, Fc = rates[j]
            vs, ws = self.frames[j][3][:3], self.frames[j][3][3:]
            # D = İc s (the first moment's rate is the momentum, ḣc = Fc_l), E = s ×* Fc:
            # ½(D + E) = [ω_s × Fc_l; ½(u + w)], ½(D - E) = [0; Fc_l × v_s + ½(u - w)]
            # with u = dĪc/dt ω_s, w = ω_s × Fc_n
            u = _lets(ctx, _sym_matvec(Id, ws))
            w = _lets(ctx, _cross(ws, Fc[3:]))
            half = _cross(ws, Fc[:3]) + [0.5 * (x + y) for x, y in zip(u, w)]
            G = _lets(ctx, [x + y for x, y in zip(_inertia_times(Ic[j], sdot[j]), half)])
            K = _lets(ctx, [x + 0.5 * (y - z) for x, y, z in zip(_cross(Fc[:3], vs), u, w)])
            sup = T.support(j)
            for i in sup:
                C[i][j] = ctx.let(_dot(self.frames[i][3], G))
            for k in sup[:-1]:
                C[j][k] = ctx.let(_dot(F[j], sdot[k]) + _dot(K, self.frames[k][3][3:]))
        return C

    def regressor(self):
        """:math:`Y(q, \\dot q, \\dot q_r, \\ddot q_r)` with :math:`Y a = M\\ddot q_r +
        S\\dot q_r + g\\ (+F_v\\dot q_r)\\ (+I_a\\ddot q_r)` for Pinocchio's 10 inertial
        parameters :math:`\\theta_l` of each body (in its joint frame).

        Body :math:`l` contributes :math:`s_i^T X_l^* W_l` to :math:`\\tau_i`
        (:math:`i \\preceq l`) with the wrench, in the body frame (motions
        :math:`x_b = X_l x`), of :math:`C = \\sum_l J_l^T[I_l\\dot J_l + B_l J_l]`:

        .. math::

            W_l = I(\\theta_l)\\alpha + \\tfrac12\\left[V\\times^*(I(\\theta_l)\\rho)
              - I(\\theta_l)(V\\times\\rho) + \\rho\\times^*(I(\\theta_l)V)\\right],

        :math:`V = J_l\\dot q`, :math:`\\rho = J_l\\dot q_r`,
        :math:`\\alpha = J_l\\ddot q_r + \\dot J_l\\dot q_r - [g_0; 0]`, linear in
        :math:`\\theta_l`: column :math:`k` is :math:`W_l` at :math:`\\theta_l = e_k`."""
        ctx, T = self.ctx, self.tree
        n = T.n
        V, sdot = self.twists
        g0 = [self.par(12 * n + k) for k in range(3)]
        rho, alpha = [], []
        for j in range(n):
            s, pj = self.frames[j][3], T.parents[j]
            rp = [0.0] * 6 if pj < 0 else rho[pj]
            ap = [-x for x in g0] + [0.0] * 3 if pj < 0 else alpha[pj]
            rho.append(_lets(ctx, [a + b * self.dqr[j] for a, b in zip(rp, s)]))
            alpha.append(_lets(ctx, [a + b * self.ddqr[j] + c * self.dqr[j]
                                     for a, b, c in zip(ap, s, sdot[j])]))
        cols = 10 * n
        Y = [[0.0] * T.regressor_columns for _ in range(n)]
        for l in range(n):
            R, o, _, _ = self.frames[l]
            local = lambda x, R=R, o=o: _lets(ctx, _matvec_t(R, [a + b for a, b in zip(
                x[:3], _cross(x[3:], o))]) + _matvec_t(R, x[3:]))
            Vb, rb, ab = local(V[l]), local(rho[l]), local(alpha[l])
            Vxr = _lets(ctx, _motion_cross(Vb, rb))
            W = []
            for k in range(10):
                I = _unit_inertia(k)
                Ir, IV = _inertia_times(I, rb), _inertia_times(I, Vb)
                W.append(_lets(ctx, [a + 0.5 * (b - c + d) for a, b, c, d in zip(
                    _inertia_times(I, ab), _force_cross(Vb, Ir), _inertia_times(I, Vxr),
                    _force_cross(rb, IV))]))
            for i in T.support(l):
                si = local(self.frames[i][3])
                for k in range(10):
                    Y[i][10 * l + k] = ctx.let(_dot(si, W[k]))
        for j in range(n):
            if T.friction_columns:
                Y[j][cols + j] = self.dqr[j]
            if T.armature_columns:
                Y[j][cols + n * T.friction_columns + j] = self.ddqr[j]
        return Y

    # the end-effector point ----------------------------------------------------------------
    def point(self):
        T = self.tree
        f = T.frame_joint
        if f < 0:
            return list(T.frame_offset)
        R, o, _, _ = self.frames[f]
        return _lets(self.ctx, [x + y for x, y in zip(o, _matvec(R, T.frame_offset))])

    def jacobian(self):
        """Columns :math:`\\partial p_e/\\partial q_k` (3 rows)."""
        T, pe = self.tree, self.point()
        cols = [[0.0] * 3 for _ in range(T.n)]
        for k in (T.support(T.frame_joint) if T.frame_joint >= 0 else []):
            _, o, a, _ = self.frames[k]
            cols[k] = a if T.kinds[k] == "P" else _lets(self.ctx, _cross(a, [x - y for x, y
                                                                        in zip(pe, o)]))
        return cols

    def jacobian_dot(self):
        ctx, T, pe = self.ctx, self.tree, self.point()
        V, _ = self.twists
        cols = [[0.0] * 3 for _ in range(T.n)]
        if T.frame_joint < 0:
            return cols

        def velocity(j, x):  # of the point x moving with body j
            return [a + b for a, b in zip(V[j][:3], _cross(V[j][3:], x))]

        ve = _lets(ctx, velocity(T.frame_joint, pe))
        for k in T.support(T.frame_joint):
            _, o, a, _ = self.frames[k]
            adot = _lets(ctx, _cross(V[k][3:], a))
            if T.kinds[k] == "P":
                cols[k] = adot
            else:
                vo = velocity(k, o)
                r = [x - y for x, y in zip(pe, o)]
                cols[k] = _lets(ctx, [x + y for x, y in zip(
                    _cross(adot, r), _cross(a, [u - w for u, w in zip(ve, vo)]))])
        return cols


def _rotation(ctx, axis, c, s):
    """:math:`R(a, q)` from :math:`c = \\cos q`, :math:`s = \\sin q` (Rodrigues); an axis
    along ±x, ±y, ±z gives the sparse matrix directly."""
    if sum(abs(v) for v in axis) == 1.0:
        k = next(i for i, v in enumerate(axis) if v != 0.0)
        sk = s if axis[k] > 0 else -s
        i, j = (k + 1) % 3, (k + 2) % 3
        R = [[0.0] * 3 for _ in range(3)]
        R[k][k] = 1.0
        R[i][i] = R[j][j] = c
        R[j][i], R[i][j] = sk, -sk
        return R
    x, y, z = axis
    omc = ctx.let(1.0 - c)
    K = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]
    return [[(c if a == b else 0.0) + s * K[a][b] + omc * (axis[a] * axis[b])
             for b in range(3)] for a in range(3)]


def _skew_times_sym(w, S):
    """:math:`\\hat w\\, \\bar I` (3×3) for the symmetric ``S`` (6 entries)."""
    cols = [_cross(w, [S[k] for k in _SYM6[c]]) for c in range(3)]
    return [[cols[c][a] for c in range(3)] for a in range(3)]


def _matvec_t(R, x):
    """:math:`R^T x`."""
    return [_dot([R[k][i] for k in range(3)], x) for i in range(3)]


def _unit_inertia(k):
    """The spatial inertia ``(m, h, Ibar)`` of the parameter vector :math:`e_k` (Pinocchio's
    order m, mcx, mcy, mcz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz; ``Ibar`` as xx, xy, xz, yy, yz, zz)."""
    th = [0.0] * 10
    th[k] = 1.0
    xx, xy, yy, xz, yz, zz = th[4:]
    return th[0], th[1:4], [xx, xy, xz, yy, yz, zz]


# ---------------------------------------------------------------------------------------
# the generated module
# ---------------------------------------------------------------------------------------
#: name: (arguments, output shape given the tree, the method of _Terms)
_FUNCTIONS = {
    "inertia": (("q", "p"), lambda t: (t.n, t.n), "inertia"),
    "coriolis_matrix": (("q", "dq", "p"), lambda t: (t.n, t.n), "coriolis_matrix"),
    "gravity": (("q", "p"), lambda t: (t.n,), "gravity"),
    "bias": (("q", "dq", "p"), lambda t: (t.n,), "bias"),
    "friction": (("dq", "p"), lambda t: (t.n,), "friction"),
    "forward_kinematics": (("q", "p"), lambda t: (len(t.task_dims),), "point"),
    "jacobian": (("q", "p"), lambda t: (len(t.task_dims), t.n), "jacobian"),
    "jacobian_dot": (("q", "dq", "p"), lambda t: (len(t.task_dims), t.n), "jacobian_dot"),
    "regressor": (("q", "dq", "dqr", "ddqr", "p"), lambda t: (t.n, t.regressor_columns),
                  "regressor"),
}


def _outputs(terms: _Terms, what: str):
    """The entries of one output: a list (vector) or a list of rows (matrix)."""
    T = terms.tree
    if what == "friction":
        return [terms.par(10 * T.n + j) * terms.dq[j] for j in range(T.n)]
    value = getattr(terms, what)()
    if what == "point":
        return [value[k] for k in T.task_dims]
    if what in ("jacobian", "jacobian_dot"):
        return [[value[j][k] for j in range(T.n)] for k in T.task_dims]
    return value


def _source_of(tree: Tree, name: str) -> str:
    args, _, what = _FUNCTIONS[name]
    code = _Code()
    n = tree.n
    sym = lambda a, k: _Sym(f"{a}[{k}]", True)
    p = [0.0 if z else sym("p", k) for k, z in enumerate(tree.zeros)]
    terms = _Terms(code, tree, *([sym(a, j) for j in range(n)] for a in ("q", "dq")), p,
                   *([sym(a, j) for j in range(n)] for a in ("dqr", "ddqr")))
    out = _outputs(terms, what)
    lines = [f"def k_{name}({', '.join(args)}, out):"] + code.lines
    if out and isinstance(out[0], list):
        lines += [f"    out[{i}, {j}] = {_text(v)}" for i, row in enumerate(out)
                  for j, v in enumerate(row)]
    else:
        lines += [f"    out[{i}] = {_text(v)}" for i, v in enumerate(out)]
    return "\n".join(lines + ["    return out", ""])


def module_source(tree: Tree) -> str:
    """The Python source of the generated module of ``tree``: ``META`` and the scalar
    kernels ``k_*`` (``math`` only, writing a preallocated ``out``)."""
    meta = {"version": _VERSION, "n": tree.n, "task_dim": len(tree.task_dims),
            "tree": repr(tree)}
    parts = ['"""Generated by roboctrl.models.urdf_kernel from a URDF tree; do not edit."""',
             "import math", "", f"META = {meta!r}", ""]
    parts += [_source_of(tree, name) for name in _FUNCTIONS]
    return "\n\n".join(parts)


@functools.cache
def _generator_hash() -> str:
    """A hash of the generator and of the translator (a changed one names new modules)."""
    from . import _straightline

    h = hashlib.sha256(_VERSION.encode())
    for mod in (__file__, _straightline.__file__):
        h.update(Path(mod).read_bytes())
    return h.hexdigest()


def module_of(tree: Tree) -> Any:
    """The generated module of ``tree`` from the cache (written on first use)."""
    key = hashlib.sha256(f"{_generator_hash()}{tree!r}".encode()).hexdigest()[:20]
    return generated_module("roboctrl_urdf", lambda: module_source(tree), key=key)


def evaluate(tree: Tree, name: str, p: np.ndarray, q: ArrayLike,
             dq: ArrayLike | None = None, dqr: ArrayLike | None = None,
             ddqr: ArrayLike | None = None) -> np.ndarray:
    """The algorithm of ``k_<name>`` on numbers (no generated code): the reference the
    generated code is written from, for tests (velocities default to zero)."""
    vec = lambda x: [0.0] * tree.n if x is None else [float(v) for v in x]
    terms = _Terms(_Numbers(), tree, vec(q), vec(dq), [float(x) for x in p], vec(dqr),
                   vec(ddqr))
    return np.array(_outputs(terms, _FUNCTIONS[name][2]), dtype=float)


# ---------------------------------------------------------------------------------------
# the check against Pinocchio, and the kernel
# ---------------------------------------------------------------------------------------
def check(robot: URDFRobot, module: Any, p: np.ndarray, *, states: int = 3,
          seed: int = 0) -> str:
    """Compare the generated functions of ``module`` (run as Python) with the robot's
    Pinocchio methods at ``states`` seeded random states; ``""`` when every term agrees
    within :data:`RTOL` of its magnitude, otherwise what differs."""
    rng = np.random.default_rng(seed)
    n, tree = robot.n, tree_of(robot)
    for _ in range(states):
        q, dq, dqr, ddqr = rng.uniform(-np.pi, np.pi, n), *rng.normal(size=(3, n))
        pairs = {
            "inertia": ((q,), robot.inertia(q)),
            "coriolis_matrix": ((q, dq), robot.coriolis_matrix(q, dq)),
            "gravity": ((q,), robot.gravity(q)),
            "bias": ((q, dq), robot.coriolis(q, dq) + robot.gravity(q)),
            "friction": ((dq,), robot.friction(dq)),
            "forward_kinematics": ((q,), robot.forward_kinematics(q)),
            "jacobian": ((q,), robot.jacobian(q)),
            "jacobian_dot": ((q, dq), robot.jacobian_dot(q, dq)),
            "regressor": ((q, dq, dqr, ddqr), robot.regressor(q, dq, dqr, ddqr)),
        }
        for name, (args, ref) in pairs.items():
            out = np.empty(_FUNCTIONS[name][1](tree))
            getattr(module, "k_" + name)(*args, p, out)
            err = float(np.abs(out - ref).max(initial=0.0))
            scale = float(np.abs(ref).max(initial=0.0))
            if not err <= RTOL * scale + 1e-14:
                return (f"its generated {name} differs from Pinocchio's by {err:.3g} "
                        f"(magnitude {scale:.3g}) at q = {np.round(q, 3).tolist()}")
    return ""


#: the kernel, or the reason there is none, of each robot of this process (a robot is
#: immutable: its check is made once, however many laws take it as their nominal model)
_MADE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def model_kernel(robot: URDFRobot) -> ModelKernel:
    """The :class:`~roboctrl.kernel.ModelKernel` of a URDF robot (module notes), or
    :class:`~roboctrl.kernel.NoKernel` with the reason it runs on Pinocchio."""
    made = _MADE.get(robot)
    if made is None:
        try:
            made = _make(robot)
        except NoKernel as exc:
            made = exc
        _MADE[robot] = made
    if isinstance(made, NoKernel):
        raise NoKernel(str(made))
    return made


def _make(robot):
    from ..kernel import kernel_key, memo

    if robot.n > MAX_JOINTS:
        raise NoKernel(f"the URDF robot {robot.source} has {robot.n} joints, more than the "
                       f"{MAX_JOINTS} of a generated kernel: it runs on Pinocchio")
    tree = tree_of(robot)
    module = module_of(tree)
    p = parameter_vector(robot)
    why = check(robot, module, p)
    if why:
        raise NoKernel(f"the URDF robot {robot.source} runs on Pinocchio: {why}")
    key = kernel_key(model_kernel, module.__name__, source_hash(module))
    return dataclasses.replace(memo(key, lambda: _build(module, tree, key)), p=p)


def _build(module, tree, key):
    """The kernel of a generated module: each ``k_*`` compiled from its text through LLVM
    (:func:`~._straightline.compile_function`; jitted on first call)."""
    from ..kernel import ModelKernel, fused_forward_dynamics
    from ._straightline import compile_function

    path = getattr(module, "__file__", "")
    source = Path(path).read_text(encoding="utf-8") if path else module_source(tree)
    fns = {name: compile_function(source, "k_" + name, contract=True) for name in _FUNCTIONS}
    n = tree.n
    dynamics = _dynamics(n, fns["inertia"], fns["bias"])
    fd = fused_forward_dynamics(n, dynamics, fns["friction"])
    return ModelKernel(n=n, p=np.zeros(0), key=key, inertia=fns["inertia"], dynamics=dynamics,
                       coriolis_matrix=fns["coriolis_matrix"], gravity=fns["gravity"],
                       friction=fns["friction"], forward_dynamics=fd,
                       forward_kinematics=fns["forward_kinematics"], jacobian=fns["jacobian"],
                       jacobian_dot=fns["jacobian_dot"], regressor=fns["regressor"],
                       regressor_columns=tree.regressor_columns, work=n * n + n,
                       task_dim=len(tree.task_dims), reuses_dynamics=True)


def _dynamics(n, inertia, bias):
    """``dynamics(q, dq, p, w)``: :math:`M` into ``w[0:n*n]`` (the composite-rigid-body
    kernel) and :math:`h = S\\dot q + g` into ``w[n*n:n*n+n]`` (Newton–Euler with
    :math:`\\ddot q = 0`: no :math:`S` matrix formed)."""
    from ..kernel import jit, matrix_view

    view = matrix_view()
    NN = n * n

    def dynamics(q, dq, p, w):
        inertia(q, p, view(w, 0, n, n))
        bias(q, dq, p, w[NN:NN + n])

    return jit(dynamics, cache=False)
