"""Numba kernels of the compiled closed loop: models, laws, references and RK4, fused.

Every kernel works on plain float64 arrays and writes its result into an ``out`` array,
so one compiled loop serves every parameter set (design principle 8). The parts are
selected by small integer codes inside one jitted function, which keeps the number of
compiled specialisations at two (one member loop, one parallel batch loop), both cached
on disk (``cache=True``; set ``NUMBA_CACHE_DIR`` where the package directory is read-only).

Model kernels follow the contract shared with the generated symbolic models:
``inertia(q, p, out)``, ``coriolis_matrix(q, dq, p, out)``, ``gravity(q, p, out)``,
``friction(dq, p, out)``, ``forward_kinematics(q, p, out)``, ``jacobian(q, p, out)``,
``jacobian_dot(q, dq, p, out)``, ``regressor(q, dq, dqr, ddqr, p, out)``;
:func:`model_kernels` returns them with the parameter vector ``p`` of a model.

Parameter vectors
-----------------
Planar2R : ``p = (a1, a2, a3, a4, a5, fv1, fv2, l1, l2)`` (formulary "Robot 2R").
CartesianRobot : ``p = (mu_1..mu_n, g_1..g_n, fv_1..fv_n, gravity_axis or -1)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["MODEL_2R", "MODEL_CARTESIAN", "model_code", "model_kernels", "model_parameters",
           "run_member", "run_batch"]

MODEL_2R = 0
MODEL_CARTESIAN = 1
MODEL_GENERATED = 2  # a generated symbolic model: its own loop module, see loop_module

# law codes
LAW_PD = 0
LAW_PD_GCANCEL = 1
LAW_PD_GCOMP = 2
LAW_PID = 3
LAW_FEEDBACK_LIN = 4
LAW_PADEN_PANJA = 5
LAW_SLOTINE_LI = 6

# reference codes
REF_CONSTANT = 0
REF_POLYNOMIAL = 1
REF_SINUSOID = 2

# status codes of a member
OK = 0
BAD_SAMPLE = 1  # the check of sample k (state, torque, bounds) failed
NONFINITE_STEP = 2  # the RK4 step produced a non-finite state at sample k

# Leaf kernels allocate nothing, so they are compiled without reference counting
# (``_nrt=False``): a call then costs no atomic increments on its array arguments, which
# otherwise dominate a 2-joint step. The loops that allocate use ``_alloc_nogil``.
_jit = njit(cache=True, error_model="numpy", _nrt=False)
_alloc_nogil = njit(cache=True, error_model="numpy", nogil=True)
_leaf = njit(cache=True, error_model="numpy", _nrt=False, inline="always")


# ---------------------------------------------------------------------------- Planar 2R --
# The loop computes the trigonometric functions of a state once per stage into
# T = (c1, s1, c2, s2, c12, s12) and shares them between the robot and the law's nominal
# model; the contract kernels (q-based) compute them and call the same T-based bodies.
@_leaf
def r2_trig(q, T):
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    T[0] = c1
    T[1] = s1
    T[2] = c2
    T[3] = s2
    T[4] = c1 * c2 - s1 * s2
    T[5] = s1 * c2 + c1 * s2


@_leaf
def _r2_inertia(T, p, out):
    out[0, 0] = p[0] + 2.0 * p[1] * T[2]
    out[0, 1] = p[2] + p[1] * T[2]
    out[1, 0] = out[0, 1]
    out[1, 1] = p[2]


@_leaf
def _r2_coriolis_matrix(T, dq, p, out):
    h = p[1] * T[3]
    out[0, 0] = -h * dq[1]
    out[0, 1] = -h * (dq[0] + dq[1])
    out[1, 0] = h * dq[0]
    out[1, 1] = 0.0


@_leaf
def _r2_gravity(T, p, out):
    out[0] = p[3] * T[0] + p[4] * T[4]
    out[1] = p[4] * T[4]


@_leaf
def _r2_regressor(T, dq, dqr, ddqr, p, out):
    c1, c2, s2, c12 = T[0], T[2], T[3], T[4]
    d1, d2, r1, r2, a1, a2 = dq[0], dq[1], dqr[0], dqr[1], ddqr[0], ddqr[1]
    out[0, 0] = a1
    out[0, 1] = c2 * (2 * a1 + a2) - s2 * (d2 * r1 + (d1 + d2) * r2)
    out[0, 2] = a2
    out[0, 3] = c1
    out[0, 4] = c12
    out[1, 0] = 0.0
    out[1, 1] = c2 * a1 + s2 * d1 * r1
    out[1, 2] = a1 + a2
    out[1, 3] = 0.0
    out[1, 4] = c12
    if out.shape[1] == 7:
        out[0, 5] = r1
        out[0, 6] = 0.0
        out[1, 5] = 0.0
        out[1, 6] = r2


@_leaf
def _r2_forward_dynamics(T, dq, tau, p, out):
    c2 = T[2]
    m11 = p[0] + 2 * p[1] * c2
    m12 = p[2] + p[1] * c2
    m22 = p[2]
    h = p[1] * T[3]
    r0 = tau[0] - (-h * (2 * dq[0] + dq[1]) * dq[1]) - (p[3] * T[0] + p[4] * T[4]) \
        - p[5] * dq[0]
    r1 = tau[1] - h * dq[0] * dq[0] - p[4] * T[4] - p[6] * dq[1]
    det = m11 * m22 - m12 * m12
    out[0] = (m22 * r0 - m12 * r1) / det
    out[1] = (m11 * r1 - m12 * r0) / det


@_jit
def r2_inertia(q, p, out):
    c2 = math.cos(q[1])
    out[0, 0] = p[0] + 2.0 * p[1] * c2
    out[0, 1] = p[2] + p[1] * c2
    out[1, 0] = out[0, 1]
    out[1, 1] = p[2]


@_jit
def r2_coriolis_matrix(q, dq, p, out):
    h = p[1] * math.sin(q[1])
    out[0, 0] = -h * dq[1]
    out[0, 1] = -h * (dq[0] + dq[1])
    out[1, 0] = h * dq[0]
    out[1, 1] = 0.0


@_jit
def r2_gravity(q, p, out):
    c12 = math.cos(q[0] + q[1])
    out[0] = p[3] * math.cos(q[0]) + p[4] * c12
    out[1] = p[4] * c12


@_jit
def r2_friction(dq, p, out):
    out[0] = p[5] * dq[0]
    out[1] = p[6] * dq[1]


@_jit
def r2_forward_kinematics(q, p, out):
    q12 = q[0] + q[1]
    out[0] = p[7] * math.cos(q[0]) + p[8] * math.cos(q12)
    out[1] = p[7] * math.sin(q[0]) + p[8] * math.sin(q12)


@_jit
def r2_jacobian(q, p, out):
    q12 = q[0] + q[1]
    s1, c1, s12, c12 = math.sin(q[0]), math.cos(q[0]), math.sin(q12), math.cos(q12)
    out[0, 0] = -(p[7] * s1 + p[8] * s12)
    out[0, 1] = -p[8] * s12
    out[1, 0] = p[7] * c1 + p[8] * c12
    out[1, 1] = p[8] * c12


@_jit
def r2_jacobian_dot(q, dq, p, out):
    q12 = q[0] + q[1]
    w1, w12 = dq[0], dq[0] + dq[1]
    s1, c1, s12, c12 = math.sin(q[0]), math.cos(q[0]), math.sin(q12), math.cos(q12)
    out[0, 0] = -(p[7] * c1 * w1 + p[8] * c12 * w12)
    out[0, 1] = -(p[8] * c12 * w12)
    out[1, 0] = -(p[7] * s1 * w1 + p[8] * s12 * w12)
    out[1, 1] = -(p[8] * s12 * w12)


@_jit
def r2_regressor(q, dq, dqr, ddqr, p, out):
    """Columns multiply (a1 … a5[, fv1, fv2]); 7 columns when ``out`` has them."""
    c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    d1, d2, r1, r2, a1, a2 = dq[0], dq[1], dqr[0], dqr[1], ddqr[0], ddqr[1]
    out[0, 0] = a1
    out[0, 1] = c2 * (2 * a1 + a2) - s2 * (d2 * r1 + (d1 + d2) * r2)
    out[0, 2] = a2
    out[0, 3] = c1
    out[0, 4] = c12
    out[1, 0] = 0.0
    out[1, 1] = c2 * a1 + s2 * d1 * r1
    out[1, 2] = a1 + a2
    out[1, 3] = 0.0
    out[1, 4] = c12
    if out.shape[1] == 7:
        out[0, 5] = r1
        out[0, 6] = 0.0
        out[1, 5] = 0.0
        out[1, 6] = r2


@_jit
def r2_forward_dynamics(q, dq, tau, p, out):
    """:math:`\\ddot q = M^{-1}(\\tau - S\\dot q - g - F_v\\dot q)`, 2×2 inverse in closed form."""
    c2 = math.cos(q[1])
    m11 = p[0] + 2 * p[1] * c2
    m12 = p[2] + p[1] * c2
    m22 = p[2]
    h = p[1] * math.sin(q[1])
    c12 = math.cos(q[0] + q[1])
    r0 = tau[0] - (-h * (2 * dq[0] + dq[1]) * dq[1]) - (p[3] * math.cos(q[0]) + p[4] * c12) \
        - p[5] * dq[0]
    r1 = tau[1] - h * dq[0] * dq[0] - p[4] * c12 - p[6] * dq[1]
    det = m11 * m22 - m12 * m12
    out[0] = (m22 * r0 - m12 * r1) / det
    out[1] = (m11 * r1 - m12 * r0) / det


# ------------------------------------------------------------------------ CartesianRobot --
@_jit
def cart_inertia(q, p, out):
    n = q.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = 0.0
        out[i, i] = p[i]


@_jit
def cart_coriolis_matrix(q, dq, p, out):
    n = q.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = 0.0


@_jit
def cart_gravity(q, p, out):
    n = q.shape[0]
    for i in range(n):
        out[i] = p[n + i]


@_jit
def cart_friction(dq, p, out):
    n = dq.shape[0]
    for i in range(n):
        out[i] = p[2 * n + i] * dq[i]


@_jit
def cart_forward_kinematics(q, p, out):
    for i in range(q.shape[0]):
        out[i] = q[i]


@_jit
def cart_jacobian(q, p, out):
    n = q.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = 1.0 if i == j else 0.0


@_jit
def cart_jacobian_dot(q, dq, p, out):
    n = q.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = 0.0


@_jit
def cart_regressor(q, dq, dqr, ddqr, p, out):
    """Columns multiply (mu_1..mu_n, g, fv_1..fv_n)."""
    n = q.shape[0]
    for i in range(n):
        for j in range(out.shape[1]):
            out[i, j] = 0.0
        out[i, i] = ddqr[i]
        out[i, n + 1 + i] = dqr[i]
    ax = int(p[3 * n])
    if ax >= 0:
        out[ax, n] = 1.0


@_jit
def cart_forward_dynamics(q, dq, tau, p, out):
    n = q.shape[0]
    for i in range(n):
        out[i] = (tau[i] - p[n + i] - p[2 * n + i] * dq[i]) / p[i]


# --------------------------------------------------------------------- model dispatch --
# ``T`` carries the per-stage trigonometric functions of the 2R (see :func:`r2_trig`).
@_leaf
def m_inertia(kind, q, T, p, out):
    if kind == MODEL_2R:
        _r2_inertia(T, p, out)
    else:
        cart_inertia(q, p, out)


@_leaf
def m_coriolis_matrix(kind, q, T, dq, p, out):
    if kind == MODEL_2R:
        _r2_coriolis_matrix(T, dq, p, out)
    else:
        cart_coriolis_matrix(q, dq, p, out)


@_leaf
def m_gravity(kind, q, T, p, out):
    if kind == MODEL_2R:
        _r2_gravity(T, p, out)
    else:
        cart_gravity(q, p, out)


@_leaf
def m_friction(kind, dq, p, out):
    if kind == MODEL_2R:
        r2_friction(dq, p, out)
    else:
        cart_friction(dq, p, out)


@_leaf
def m_regressor(kind, q, T, dq, dqr, ddqr, p, out):
    if kind == MODEL_2R:
        _r2_regressor(T, dq, dqr, ddqr, p, out)
    else:
        cart_regressor(q, dq, dqr, ddqr, p, out)


@_leaf
def m_forward_dynamics(kind, share, q, T, dq, tau, p, out, M, S, va, vb, vc):
    """``M``, ``S``, ``va``, ``vb``, ``vc`` are scratch of the generic n-joint solve; with
    ``share`` the law left there M(q), S(q, dq) and g(q) of the same model and state."""
    if kind == MODEL_2R:
        _r2_forward_dynamics(T, dq, tau, p, out)
    else:
        cart_forward_dynamics(q, dq, tau, p, out)


# -------------------------------------------------------------------------- references --
# Hot-path rule: no array slicing (each view costs reference-count traffic); scratch rows
# of the work array ``W`` are addressed by index.
R_E, R_DE, R_R, R_DR, R_DDR, R_A = 0, 1, 2, 3, 4, 5


@_leaf
def _horner(c, off, x):
    """Horner evaluation of the 10 coefficients ``c[off:off+10]`` (lowest first)."""
    y = c[off + 9]
    for i in range(8, -1, -1):
        y = c[off + i] + y * x
    return y


@_leaf
def ref_eval(kind, rp, n, t, W):
    """:math:`(q_d, \\dot q_d, \\ddot q_d)(t)` of a Constant, Polynomial or Sinusoid → rows of W."""
    if kind == REF_CONSTANT:
        for i in range(n):
            W[R_R, i] = rp[i]
            W[R_DR, i] = 0.0
            W[R_DDR, i] = 0.0
    elif kind == REF_POLYNOMIAL:
        # rp = (t0, T, s coeffs[10], s' coeffs[10], s'' coeffs[10], q0[n], qf[n])
        t0, T = rp[0], rp[1]
        tau = (t - t0) / T
        tau = min(max(tau, 0.0), 1.0)
        inside = 1.0 if (t >= t0 and t <= t0 + T) else 0.0
        s0 = _horner(rp, 2, tau)
        s1 = _horner(rp, 12, tau) / T * inside
        s2 = _horner(rp, 22, tau) / T**2 * inside
        for i in range(n):
            d = rp[32 + n + i] - rp[32 + i]
            W[R_R, i] = rp[32 + i] + s0 * d
            W[R_DR, i] = 0.0 + s1 * d
            W[R_DDR, i] = 0.0 + s2 * d
    else:
        # rp = (offset[n], amplitude[n], omega[n], phase[n])
        prev, s, c = math.nan, 0.0, 0.0
        for i in range(n):
            A, w = rp[n + i], rp[2 * n + i]
            arg = w * t + rp[3 * n + i]
            if arg != prev:  # joints with the same frequency and phase share sin, cos
                s, c = math.sin(arg), math.cos(arg)
                prev = arg
            W[R_R, i] = rp[i] + A * s
            W[R_DR, i] = A * w * c
            W[R_DDR, i] = A * w**2 * (-s)


# -------------------------------------------------------------------------------- laws --
@_leaf
def _mv(A, W, row, n, out):
    """out += A · W[row, :n]"""
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += A[i, j] * W[row, j]
        out[i] += acc


@_leaf
def _mva(A, x, n, out):
    """out += A · x"""
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += A[i, j] * x[j]
        out[i] += acc


@_leaf
def _mvrow(A, x, n, W, row):
    """W[row] += A · x"""
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += A[i, j] * x[j]
        W[row, i] += acc


@_leaf
def law_eval(lk, t, q, T, dq, z, K1, K2, K3, K4, V1, V2, mkn, pn, rk, rp, u, dz,
             W, va, vb, vc, M, S, Y):
    """The command ``u`` and the law's ``dz`` at ``(t, q, dq, z)``.

    ``W`` (6, n) holds scratch rows; ``va``, ``vb``, ``vc`` (n,), ``M``, ``S`` (n, n) and
    ``Y`` (n, r) are scratch arrays for the model kernels.
    """
    n = q.shape[0]
    for i in range(n):
        u[i] = 0.0
    if lk <= LAW_PD_GCOMP:
        # u = K_P (q_d - q) - K_D dq  [+ g^(q) | + g^(q_d)]
        for i in range(n):
            va[i] = V1[i] - q[i]
            vb[i] = 0.0
        _mva(K1, va, n, u)
        _mva(K2, dq, n, vb)
        for i in range(n):
            u[i] -= vb[i]
        if lk == LAW_PD_GCANCEL:
            m_gravity(mkn, q, T, pn, vc)
            for i in range(n):
                u[i] += vc[i]
        elif lk == LAW_PD_GCOMP:
            for i in range(n):
                u[i] += V2[i]
        return
    if t != W[6, 0]:  # stages 2 and 3 share their time
        ref_eval(rk, rp, n, t, W)
        W[6, 0] = t
    for i in range(n):
        W[R_E, i] = W[R_R, i] - q[i]
        W[R_DE, i] = W[R_DR, i] - dq[i]
    if lk == LAW_PID:
        # u = K_P e + K_I z + K_D de, dz = e
        _mv(K1, W, R_E, n, u)
        _mva(K3, z, n, u)
        _mv(K2, W, R_DE, n, u)
        for i in range(n):
            dz[i] = W[R_E, i]
        return
    if lk == LAW_FEEDBACK_LIN:
        # u = M^(q)[ddq_d + K_P e + K_D de] + S^(q, dq) dq + g^(q) + F^_v dq
        for i in range(n):
            va[i] = W[R_DDR, i]
        _mv(K1, W, R_E, n, va)
        _mv(K2, W, R_DE, n, va)
        m_inertia(mkn, q, T, pn, M)
        _mva(M, va, n, u)
        m_coriolis_matrix(mkn, q, T, dq, pn, S)
        _mva(S, dq, n, u)
        m_gravity(mkn, q, T, pn, vb)
        m_friction(mkn, dq, pn, vc)
        for i in range(n):
            u[i] += vb[i] + vc[i]
        return
    if lk == LAW_PADEN_PANJA:
        # u = M^ ddq_d + S^(q, dq) dq_d + g^ + F^_v dq_d + K_P e + K_D de
        for i in range(n):
            va[i] = W[R_DR, i]
        m_inertia(mkn, q, T, pn, M)
        _mv(M, W, R_DDR, n, u)
        m_coriolis_matrix(mkn, q, T, dq, pn, S)
        _mva(S, va, n, u)
        m_gravity(mkn, q, T, pn, vb)
        m_friction(mkn, va, pn, vc)
        for i in range(n):
            u[i] += vb[i] + vc[i]
        _mv(K1, W, R_E, n, u)
        _mv(K2, W, R_DE, n, u)
        return
    # Slotine–Li: dq_r = dq_d + Λ e, ddq_r = ddq_d + Λ de, s = dq_r - dq,
    # u = Y(q, dq, dq_r, ddq_r) â + K_D s, dâ = Γ Yᵀ s
    for i in range(n):
        va[i] = W[R_DR, i]
        vb[i] = W[R_DDR, i]
    _mv(K3, W, R_E, n, va)
    _mv(K3, W, R_DE, n, vb)
    for i in range(n):
        vc[i] = va[i] - dq[i]
    m_regressor(mkn, q, T, dq, va, vb, pn, Y)
    nr = Y.shape[1]
    for i in range(n):
        acc = 0.0
        for j in range(nr):
            acc += Y[i, j] * z[j]
        u[i] = acc
    _mva(K2, vc, n, u)
    for j in range(nr):
        dz[j] = 0.0
    for k in range(nr):
        acc = 0.0
        for i in range(n):
            acc += Y[i, k] * vc[i]
        for j in range(nr):
            dz[j] += K4[j, k] * acc


# ---------------------------------------------------------------------- the fused loop --
@_leaf
def _bad(x, u, n, sb, tb):
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return True
    for i in range(n):
        if not math.isfinite(u[i]):
            return True
    for i in range(2 * n):
        if abs(x[i]) > sb:
            return True
    for i in range(n):
        if abs(u[i]) > tb:
            return True
    return False


@_alloc_nogil
def run_member(b, t, n, mk, p, lk, K1, K2, K3, K4, V1, V2, mkn, pn, rk, rp, dist, share,
               nr, sb, tb, X, U, status, fail):
    """Integrate batch member ``b`` with RK4 on the grid ``t``; write ``X[:, b]``, ``U[:, b]``.

    On a bad sample (non-finite, ``|q|, |dq| > sb``, ``|u| > tb``) the member stops and
    ``status[b]``/``fail[b]`` say what happened at which sample. This allocates the
    member's scratch arrays; the loop itself (:func:`_member_loop`) runs without
    reference counting.
    """
    nx = X.shape[2]
    nz = nx - 2 * n
    _member_loop(b, t, n, mk, p, lk, K1, K2, K3, K4, V1, V2, mkn, pn, rk, rp, dist, share,
                 sb, tb, X, U, status, fail, X[0, b].copy(), np.empty(nx), np.empty((4, nx)),
                 np.empty(n), np.empty(n), np.empty(n), np.empty(nz), np.empty(nz),
                 np.empty(n), np.empty(n), np.full((7, n), np.nan), np.zeros(n), np.zeros(n),
                 np.zeros(n), np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, max(nr, 1))),
                 np.zeros(8))


@_jit
def _member_loop(b, t, n, mk, p, lk, K1, K2, K3, K4, V1, V2, mkn, pn, rk, rp, dist, share,
                 sb, tb, X, U, status, fail, x, xs, kk, u, q, dq, z, dz, tau, ddq,
                 W, va, vb, vc, M, S, Y, T):
    """The RK4 loop of one member. The four stages run in one loop with the vector field
    written out in place."""
    nx = X.shape[2]
    nz = nx - 2 * n
    steps = t.shape[0] - 1
    h = t[steps] / steps
    Kb1, Kb2, Kb3, Kb4 = K1[b], K2[b], K3[b], K4[b]
    Vb1, Vb2, db = V1[b], V2[b], dist[b]
    hh = 0.5 * h
    h6 = h / 6.0
    for k in range(steps + 1):
        tk = t[k]
        last = k == steps
        for st in range(1 if last else 4):
            # the stage state xs and time ts
            if st == 0:
                ts = tk
                for i in range(nx):
                    xs[i] = x[i]
            elif st == 3:
                ts = tk + h
                for i in range(nx):
                    xs[i] = x[i] + h * kk[2, i]
            else:
                ts = tk + hh
                for i in range(nx):
                    xs[i] = x[i] + hh * kk[st - 1, i]
            # the closed-loop vector field at (ts, xs)
            for i in range(n):
                q[i] = xs[i]
                dq[i] = xs[n + i]
            for i in range(nz):
                z[i] = xs[2 * n + i]
            if mk == MODEL_2R or mkn == MODEL_2R:
                r2_trig(q, T)
            law_eval(lk, ts, q, T, dq, z, Kb1, Kb2, Kb3, Kb4, Vb1, Vb2, mkn, pn, rk, rp, u, dz,
                     W, va, vb, vc, M, S, Y)
            if st == 0:
                for i in range(n):
                    U[k, b, i] = u[i]
                if _bad(x, u, n, sb, tb):
                    status[b] = BAD_SAMPLE
                    fail[b] = k
                    return
                if last:
                    break
            for i in range(n):
                tau[i] = u[i] + db[i]
            m_forward_dynamics(mk, share, q, T, dq, tau, p, ddq, M, S, va, vb, vc)
            for i in range(n):
                kk[st, i] = dq[i]
                kk[st, n + i] = ddq[i]
            for i in range(nz):
                kk[st, 2 * n + i] = dz[i]
        if last:
            break
        finite = True
        for i in range(nx):
            x[i] = x[i] + h6 * (kk[0, i] + 2.0 * (kk[1, i] + kk[2, i]) + kk[3, i])
            X[k + 1, b, i] = x[i]
            if not math.isfinite(x[i]):
                finite = False
        if not finite:
            status[b] = NONFINITE_STEP
            fail[b] = k + 1
            return
    status[b] = OK
    fail[b] = -1


@njit(cache=True, error_model="numpy", nogil=True)
def run_batch(b0, b1, t, n, mk, p, lk, K1, K2, K3, K4, V1, V2, mkn, pn, rk, rp, dist, share,
              nr, sb, tb, X, U, status, fail):
    """:func:`run_member` for the members ``b0 … b1-1``, without the GIL.

    Parallelism across cores comes from Python threads running disjoint ranges
    (:func:`roboctrl.simulation.compiled` splits the batch); this compiles far faster than
    a ``parallel=True`` loop and the members are independent anyway.
    """
    for b in range(b0, b1):
        run_member(b, t, n, mk, p, lk, K1, K2, K3, K4, V1, V2, mkn, pn, rk, rp, dist, share,
                   nr, sb, tb, X, U, status, fail)


# ----------------------------------------------------------------- model registration --
def model_code(model) -> int | None:
    """The integer code of a model with built-in kernels, or ``None``."""
    from ..models.linear import CartesianRobot
    from ..models.planar2r import Planar2R

    if type(model) is Planar2R:
        return MODEL_2R
    if type(model) is CartesianRobot:
        return MODEL_CARTESIAN
    if type(model).__name__ == "GeneratedModel" and hasattr(model, "compiled_kernels"):
        return MODEL_GENERATED
    return None


def model_parameters(model) -> np.ndarray:
    """The parameter vector ``p`` of the kernels of ``model`` (see the module notes)."""
    code = model_code(model)
    if code == MODEL_2R:
        a = model.coefficients
        return np.array([a["a1"], a["a2"], a["a3"], a["a4"], a["a5"], *model.fv, *model.l],
                        dtype=float)
    if code == MODEL_CARTESIAN:
        ax = -1.0 if model.gravity_axis is None else float(model.gravity_axis)
        return np.concatenate([model._mu, model._gvec, np.asarray(model.fv, float), [ax]])
    if code == MODEL_GENERATED:
        return np.ascontiguousarray(model.compiled_kernels()[1], dtype=float)
    raise TypeError(f"model: no compiled kernels for {type(model).__name__}")


def model_kernels(model):
    """``(kernels, p)``: the plain-Python kernels of a built-in model and its parameters.

    >>> from roboctrl.models import Planar2R
    >>> kernels, p = model_kernels(Planar2R())
    >>> g = np.empty(2)
    >>> kernels["gravity"](np.zeros(2), p, g)
    >>> g
    array([19.62 ,  4.905])
    """
    code = model_code(model)
    if code is None:
        raise TypeError(f"model: no compiled kernels for {type(model).__name__}")
    prefix = "r2_" if code == MODEL_2R else "cart_"
    names = ("inertia", "coriolis_matrix", "gravity", "friction", "forward_kinematics",
             "jacobian", "jacobian_dot", "regressor", "forward_dynamics")
    mod = globals()
    return {k: mod[prefix + k].py_func for k in names}, model_parameters(model)


# ------------------------------------------------------------- generated-model loops --
# A generated symbolic model brings its own kernels (plain Python in a generated file).
# Its loop is this module's loop source with the model dispatch bound to those kernels,
# written next to the model's file and compiled with cache=True, so each model structure
# compiles once per machine, and one compiled loop serves every parameter set of it.
_LOOP_PARTS = ("_horner", "ref_eval", "_mv", "_mva", "law_eval", "_bad", "r2_trig",
               "_member_loop", "run_member", "run_batch")

_GENERATED_DISPATCH = r"""
_s_inertia = _jit(_sym.k_inertia)
_s_coriolis_matrix = _jit(_sym.k_coriolis_matrix)
_s_gravity = _jit(_sym.k_gravity)
_s_friction = _jit(_sym.k_friction)
_s_regressor = _jit(_sym.k_regressor)


@_leaf
def m_inertia(kind, q, T, p, out):
    _s_inertia(q, p, out)


@_leaf
def m_coriolis_matrix(kind, q, T, dq, p, out):
    _s_coriolis_matrix(q, dq, p, out)


@_leaf
def m_gravity(kind, q, T, p, out):
    _s_gravity(q, p, out)


@_leaf
def m_friction(kind, dq, p, out):
    _s_friction(dq, p, out)


@_leaf
def m_regressor(kind, q, T, dq, dqr, ddqr, p, out):
    _s_regressor(q, dq, dqr, ddqr, p, out)


@_jit
def m_forward_dynamics(kind, share, q, T, dq, tau, p, out, M, S, va, vb, vc):
    # M ddq = tau - S dq - g - F dq, by an in-place Cholesky factorisation of M; with
    # share the law (same model, same state) has left M, S and g in M, S and vb
    n = q.shape[0]
    if share == 0:
        _s_inertia(q, p, M)
        _s_coriolis_matrix(q, dq, p, S)
        _s_gravity(q, p, vb)
    _s_friction(dq, p, vc)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += S[i, j] * dq[j]
        out[i] = tau[i] - acc - vb[i] - vc[i]
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d -= M[j, k] * M[j, k]
        d = math.sqrt(d)
        M[j, j] = d
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= M[i, k] * M[j, k]
            M[i, j] = s / d
    for i in range(n):
        s = out[i]
        for k in range(i):
            s -= M[i, k] * out[k]
        out[i] = s / M[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= M[k, i] * out[k]
        out[i] = s / M[i, i]
"""

_LOOP_MODULES: dict = {}


def loop_module(model):
    """The compiled-loop module of a generated symbolic ``model`` (written once, cached)."""
    import hashlib
    import importlib.util
    import inspect
    import os
    import sys
    import tempfile
    from pathlib import Path

    sym_file = Path(model.module.__file__)
    memo = (str(sym_file), model.module.__name__)
    if memo in _LOOP_MODULES:
        return _LOOP_MODULES[memo]
    body = [inspect.getsource(globals()[name].py_func) for name in _LOOP_PARTS]
    consts = [k for k, v in globals().items()
              if k.isupper() and isinstance(v, int) and not k.startswith("_")]
    src = "\n".join([
        f'"""Compiled closed loop for the generated model {sym_file.name}; do not edit."""',
        "import importlib.util", "import math", "import sys", "", "import numpy as np",
        "from numba import njit", "",
        f"from roboctrl.simulation.kernels import {', '.join(sorted(consts))}",
        "", f"_spec = importlib.util.spec_from_file_location({model.module.__name__!r}, "
        f"{str(sym_file)!r})", "_sym = sys.modules.get(_spec.name)", "if _sym is None:",
        "    _sym = importlib.util.module_from_spec(_spec)",
        "    sys.modules[_spec.name] = _sym  # numba's cache re-imports it by name",
        "    _spec.loader.exec_module(_sym)", "",
        '_jit = njit(cache=True, error_model="numpy", _nrt=False)',
        '_alloc_nogil = njit(cache=True, error_model="numpy", nogil=True)',
        '_leaf = njit(cache=True, error_model="numpy", _nrt=False, inline="always")',
        _GENERATED_DISPATCH, "", *body])
    key = hashlib.sha1((src + sym_file.read_text()).encode()).hexdigest()[:16]
    mod = _LOOP_MODULES.get(key)
    if mod is not None:
        _LOOP_MODULES[memo] = mod
        return mod
    path = sym_file.parent / f"roboctrl_loop_{key}.py"
    if not path.exists():
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            fh.write(src)
        os.replace(tmp, path)
    name = f"roboctrl_loop_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    _LOOP_MODULES[key] = _LOOP_MODULES[memo] = mod
    return mod
