"""Numba kernels of the compiled closed loop: models, laws, references and RK4, fused.

Every kernel works on plain float64 arrays and writes its result into an ``out`` array,
so one compiled loop serves every parameter set (design principle 8). This module is the
source library of the loops: :func:`loop_module` writes, for one combination of robot
model, nominal model, law and reference, a module with the loop bound to exactly those
kernels (``law_eval``, ``ref_eval``, ``m_*``) into the cache directory
(:func:`cache_dir`) and compiles it with ``cache=True``, so a first call compiles only
the parts that closed loop uses and later processes load it from disk (set
``NUMBA_CACHE_DIR`` where the cache directory is read-only).

Two loops: :func:`run_batch` integrates the members of a batch one after the other
through the array kernels below (every model, law and reference); :func:`run_lanes`
integrates the planar 2R under a joint-space law with the members of a block side by
side, so that LLVM vectorises across them (scalar inlined kernels, a vectorisable
sine and cosine :func:`lane_sincos`).

Model kernels follow the contract shared with the generated symbolic models:
``inertia(q, p, out)``, ``coriolis_matrix(q, dq, p, out)``, ``gravity(q, p, out)``,
``friction(dq, p, out)``, ``forward_kinematics(q, p, out)``, ``jacobian(q, p, out)``,
``jacobian_dot(q, dq, p, out)``, ``regressor(q, dq, dqr, ddqr, p, out)``;
:func:`model_kernels` returns them with the parameter vector ``p`` of a model.

Parameter vectors
-----------------
Planar2R : ``p = (a1, a2, a3, a4, a5, fv1, fv2, l1, l2)`` (formulary "Robot 2R").
CartesianRobot : ``p = (mu_1..mu_n, g_1..g_n, fv_1..fv_n, gravity_axis or -1)``.
PlanarArm : ``p = (g0, l_1..l_n, beta_1..beta_n, fv_1..fv_n, A_11..A_nn)`` (no regressor).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["MODEL_2R", "MODEL_CARTESIAN", "MODEL_GENERATED", "model_code", "model_kernels",
           "model_parameters", "loop_module", "loop_source", "cache_dir"]

MODEL_2R = 0
MODEL_CARTESIAN = 1
MODEL_GENERATED = 2  # a generated symbolic model: its own loop module, see loop_module
MODEL_PLANAR = 3  # PlanarArm (closed-form planar nR)

# law codes
LAW_PD = 0
LAW_PD_GCANCEL = 1
LAW_PD_GCOMP = 2
LAW_PID = 3
LAW_FEEDBACK_LIN = 4
LAW_PADEN_PANJA = 5
LAW_SLOTINE_LI = 6
LAW_CARTESIAN_FL = 7
LAW_TASK_FRAME = 8

# reference codes
REF_CONSTANT = 0
REF_POLYNOMIAL = 1
REF_SINUSOID = 2
REF_ELLIPSE = 3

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
_batch = njit(cache=True, error_model="numpy", _nrt=False, nogil=True)
# kernels shared by every loop module: compiled once (per machine, cached), called from the
# loops; numba links their code into each loop, where LLVM inlines it
_shared = njit(cache=True, error_model="numpy", _nrt=False)


# ---------------------------------------------------------------------------- Planar 2R --
# The loop computes the trigonometric functions of a state once per stage into
# T = (c1, s1, c2, s2, c12, s12) and shares them between the robot and the law's nominal
# model; the contract kernels (q-based) compute them and call the same T-based bodies.
@_shared
def r2_trig(q, T):
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    T[0] = c1
    T[1] = s1
    T[2] = c2
    T[3] = s2
    T[4] = c1 * c2 - s1 * s2
    T[5] = s1 * c2 + c1 * s2


@_shared
def _r2_inertia(kind, q, T, p, out):
    out[0, 0] = p[0] + 2.0 * p[1] * T[2]
    out[0, 1] = p[2] + p[1] * T[2]
    out[1, 0] = out[0, 1]
    out[1, 1] = p[2]


@_shared
def _r2_coriolis_matrix(kind, q, T, dq, p, out):
    h = p[1] * T[3]
    out[0, 0] = -h * dq[1]
    out[0, 1] = -h * (dq[0] + dq[1])
    out[1, 0] = h * dq[0]
    out[1, 1] = 0.0


@_shared
def _r2_gravity(kind, q, T, p, out):
    out[0] = p[3] * T[0] + p[4] * T[4]
    out[1] = p[4] * T[4]


@_shared
def _r2_regressor(kind, q, T, dq, dqr, ddqr, p, out):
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
def r2_accel(tau1, tau2, v1, v2, c1, c2, s2, c12, a1, a2, a3, a4, a5, f1, f2):
    """:math:`\\ddot q = M^{-1}(\\tau - S\\dot q - g - F_v\\dot q)` of the 2R, scalar, with
    the 2×2 inverse in closed form (``a1 … a5, f1, f2`` = a1 … a5, fv1, fv2)."""
    m11 = a1 + 2.0 * a2 * c2
    m12 = a3 + a2 * c2
    m22 = a3
    h = a2 * s2
    r0 = tau1 - (-h * (2.0 * v1 + v2) * v2) - (a4 * c1 + a5 * c12) - f1 * v1
    r1 = tau2 - h * v1 * v1 - a5 * c12 - f2 * v2
    det = m11 * m22 - m12 * m12
    return (m22 * r0 - m12 * r1) / det, (m11 * r1 - m12 * r0) / det


@_shared
def _r2_forward_dynamics(kind, share, q, T, dq, tau, p, out, M, S, va, vb, vc):
    out[0], out[1] = r2_accel(tau[0], tau[1], dq[0], dq[1], T[0], T[2], T[3], T[4],
                              p[0], p[1], p[2], p[3], p[4], p[5], p[6])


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


@_shared
def _r2_friction(kind, dq, p, out):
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


@_leaf
def _r2_tuple(q):
    """The per-stage trigonometric functions T of :func:`r2_trig`, as a tuple."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    return (c1, s1, c2, s2, c1 * c2 - s1 * s2, s1 * c2 + c1 * s2)


@_jit
def r2_regressor(q, dq, dqr, ddqr, p, out):
    """Columns multiply (a1 … a5[, fv1, fv2]); 7 columns when ``out`` has them."""
    _r2_regressor(MODEL_2R, q, _r2_tuple(q), dq, dqr, ddqr, p, out)


@_jit
def r2_forward_dynamics(q, dq, tau, p, out):
    """:math:`\\ddot q = M^{-1}(\\tau - S\\dot q - g - F_v\\dot q)`, 2×2 inverse in closed form."""
    c1, s1, c2, s2, c12, _ = _r2_tuple(q)
    out[0], out[1] = r2_accel(tau[0], tau[1], dq[0], dq[1], c1, c2, s2, c12,
                              p[0], p[1], p[2], p[3], p[4], p[5], p[6])


# ------------------------------------------------------------------------ CartesianRobot --
# The bodies have the loop's dispatch signatures (``kind``, ``T`` unused); the contract
# kernels call them.
@_shared
def _cart_inertia(kind, q, T, p, out):
    n = q.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = 0.0
        out[i, i] = p[i]


@_shared
def _cart_coriolis_matrix(kind, q, T, dq, p, out):
    n = q.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = 0.0


@_shared
def _cart_gravity(kind, q, T, p, out):
    n = q.shape[0]
    for i in range(n):
        out[i] = p[n + i]


@_shared
def _cart_friction(kind, dq, p, out):
    n = dq.shape[0]
    for i in range(n):
        out[i] = p[2 * n + i] * dq[i]


@_shared
def _cart_regressor(kind, q, T, dq, dqr, ddqr, p, out):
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


@_shared
def _cart_forward_dynamics(kind, share, q, T, dq, tau, p, out, M, S, va, vb, vc):
    n = q.shape[0]
    for i in range(n):
        out[i] = (tau[i] - p[n + i] - p[2 * n + i] * dq[i]) / p[i]


@_jit
def cart_inertia(q, p, out):
    _cart_inertia(MODEL_CARTESIAN, q, q, p, out)


@_jit
def cart_coriolis_matrix(q, dq, p, out):
    _cart_coriolis_matrix(MODEL_CARTESIAN, q, q, dq, p, out)


@_jit
def cart_gravity(q, p, out):
    _cart_gravity(MODEL_CARTESIAN, q, q, p, out)


@_jit
def cart_friction(dq, p, out):
    _cart_friction(MODEL_CARTESIAN, dq, p, out)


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
    _cart_regressor(MODEL_CARTESIAN, q, q, dq, dqr, ddqr, p, out)


@_jit
def cart_forward_dynamics(q, dq, tau, p, out):
    _cart_forward_dynamics(MODEL_CARTESIAN, 0, q, q, dq, tau, p, out, out, out, out, out, out)


# ---------------------------------------------------------------------------- PlanarArm --
# p = (g0, l_1..l_n, β_1..β_n, fv_1..fv_n, A (n × n, row-major)); cos φ_j, sin φ_j of the
# absolute angles φ = Lq go to T[8 : 8 + 2n] (T[0:6] stays the 2R's). M = LᵀHL and
# S = LᵀS_φL are double suffix sums of H and S_φ, done in place.
T_PA = 8


@_shared
def _pa_trig(q, T):
    n = q.shape[0]
    phi = 0.0
    for j in range(n):
        phi += q[j]
        T[T_PA + j] = math.cos(phi)
        T[T_PA + n + j] = math.sin(phi)


@_shared
def _suffix2(out, n):
    """out[a, b] ← Σ_{j ≥ a, k ≥ b} out[j, k] (the sandwich Lᵀ X L)."""
    for j in range(n):
        for k in range(n - 2, -1, -1):
            out[j, k] += out[j, k + 1]
    for k in range(n):
        for j in range(n - 2, -1, -1):
            out[j, k] += out[j + 1, k]


@_shared
def _pa_inertia(kind, q, T, p, out):
    n = q.shape[0]
    _pa_trig(q, T)
    a0 = 1 + 3 * n
    for j in range(n):
        cj, sj = T[T_PA + j], T[T_PA + n + j]
        for k in range(n):
            ck, sk = T[T_PA + k], T[T_PA + n + k]
            out[j, k] = p[a0 + j * n + k] * (cj * ck + sj * sk)
    _suffix2(out, n)


@_shared
def _pa_coriolis_matrix(kind, q, T, dq, p, out):
    n = q.shape[0]
    _pa_trig(q, T)
    a0 = 1 + 3 * n
    for j in range(n):
        cj, sj = T[T_PA + j], T[T_PA + n + j]
        dphi = 0.0
        for k in range(n):
            dphi += dq[k]
            ck, sk = T[T_PA + k], T[T_PA + n + k]
            out[j, k] = p[a0 + j * n + k] * (sj * ck - cj * sk) * dphi
    _suffix2(out, n)


@_shared
def _pa_gravity(kind, q, T, p, out):
    n = q.shape[0]
    _pa_trig(q, T)
    acc = 0.0
    for j in range(n - 1, -1, -1):
        acc += p[0] * p[1 + n + j] * T[T_PA + j]
        out[j] = acc


@_shared
def _pa_friction(kind, dq, p, out):
    n = dq.shape[0]
    for i in range(n):
        out[i] = p[1 + 2 * n + i] * dq[i]


@_shared
def _pa_kinematics(kind, q, T, dq, p, W, J, Jd):
    """p = Σ l_j(cos φ_j, sin φ_j) → W[R_P], J and J̇ (2 × n, suffix sums over the links)."""
    n = q.shape[0]
    _pa_trig(q, T)
    px, py = 0.0, 0.0
    dphi = 0.0
    for j in range(n):
        dphi += dq[j]
        lj, cj, sj = p[1 + j], T[T_PA + j], T[T_PA + n + j]
        px += lj * cj
        py += lj * sj
        J[0, j] = -lj * sj
        J[1, j] = lj * cj
        Jd[0, j] = -lj * dphi * cj
        Jd[1, j] = -lj * dphi * sj
    W[R_P, 0] = px
    W[R_P, 1] = py
    for j in range(n - 2, -1, -1):
        for i in range(2):
            J[i, j] += J[i, j + 1]
            Jd[i, j] += Jd[i, j + 1]


@_shared
def _chol_solve(M, out, n):
    """out ← M⁻¹ out by an in-place Cholesky factorisation of the SPD matrix M."""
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


@_shared
def _pa_forward_dynamics(kind, share, q, T, dq, tau, p, out, M, S, va, vb, vc):
    """M q̈ = τ − S q̇ − g − F_v q̇ (M, S, g of the robot into the scratch M, S, vb)."""
    n = q.shape[0]
    _pa_inertia(kind, q, T, p, M)
    _pa_coriolis_matrix(kind, q, T, dq, p, S)
    _pa_gravity(kind, q, T, p, vb)
    _pa_friction(kind, dq, p, vc)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += S[i, j] * dq[j]
        out[i] = tau[i] - acc - vb[i] - vc[i]
    _chol_solve(M, out, n)


# ----------------------------------------------------------------- model dispatch --
# The loop calls the model through ``m_*`` functions: the nominal model of the law through
# ``m_inertia`` … ``m_jacobian_dot``, the simulated robot through ``m_forward_dynamics``.
# Each specialised loop module binds them to one model kind (see :func:`loop_source`); the
# ``kind`` argument is kept so that every law and loop kernel has one source.
_NOMINAL_DISPATCH = {
    MODEL_2R: """
m_inertia = _r2_inertia
m_coriolis_matrix = _r2_coriolis_matrix
m_gravity = _r2_gravity
m_friction = _r2_friction
m_regressor = _r2_regressor
m_kinematics = _r2_kinematics
""",
    MODEL_PLANAR: """
m_inertia = _pa_inertia
m_coriolis_matrix = _pa_coriolis_matrix
m_gravity = _pa_gravity
m_friction = _pa_friction
m_regressor = None  # no regressor kernel: plan refuses Slotine-Li on a PlanarArm
m_kinematics = _pa_kinematics
""",
    MODEL_CARTESIAN: """
m_inertia = _cart_inertia
m_coriolis_matrix = _cart_coriolis_matrix
m_gravity = _cart_gravity
m_friction = _cart_friction
m_regressor = _cart_regressor
m_kinematics = _cart_kinematics
""",
}
_ROBOT_DISPATCH = {MODEL_2R: "m_forward_dynamics = _r2_forward_dynamics\n",
                   MODEL_PLANAR: "m_forward_dynamics = _pa_forward_dynamics\n",
                   MODEL_CARTESIAN: "m_forward_dynamics = _cart_forward_dynamics\n"}


# -------------------------------------------------------------------------- references --
# The kernels run without reference counting (``_nrt=False``), so a row view ``W[R_E]``
# of the work array costs nothing; scratch rows are named by the indices below. A reference kernel writes
# (r, dr, ddr[, dddr]) of its first ``n`` coordinates into rows R_R, R_DR, R_DDR[, R_J].
R_E, R_DE, R_R, R_DR, R_DDR, R_A, R_T = 0, 1, 2, 3, 4, 5, 6
R_J, R_P, R_DP, R_ACC, R_B, R_X, R_Y = 7, 8, 9, 10, 11, 12, 13
W_ROWS = 14


@_shared
def _horner(c, off, x):
    """Horner evaluation of the 10 coefficients ``c[off:off+10]`` (lowest first)."""
    y = c[off + 9]
    for i in range(8, -1, -1):
        y = c[off + i] + y * x
    return y


@_shared
def ref_constant(rp, n, t, W):
    for i in range(n):
        W[R_R, i] = rp[i]
        W[R_DR, i] = 0.0
        W[R_DDR, i] = 0.0


@_shared
def ref_polynomial(rp, n, t, W):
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


@_shared
def ref_sinusoid(rp, n, t, W):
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


@_shared
def ref_ellipse(rp, n, t, W):
    """:class:`~roboctrl.trajectory.Ellipse` up to the jerk (rows R_R … R_DDR, R_J).

    ``rp = (cx, cy, a, b, omega, phase, cos tilt, sin tilt, omega_final, ramp_time or -1)``.
    """
    w0, Tr = rp[4], rp[9]
    if Tr < 0.0:
        f, f1, f2, f3 = rp[5] + w0 * t, w0, 0.0, 0.0
    else:
        tau = min(max(t / Tr, 0.0), 1.0)
        inside = 1.0 if (t > 0.0 and t < Tr) else 0.0
        dw = rp[8] - w0
        t2, t3 = tau * tau, tau * tau * tau
        t4, t5 = t3 * tau, t3 * t2
        S = 2.5 * t4 - 3.0 * t5 + t3 * t3
        s = 10 * t3 - 15 * t4 + 6 * t5
        ds = (30 * t2 - 60 * t3 + 30 * t4) * inside
        dds = (60 * tau - 180 * t2 + 120 * t3) * inside
        f = rp[5] + w0 * t + dw * (Tr * S + max(t - Tr, 0.0))
        f1 = w0 + dw * s
        f2 = dw * ds / Tr
        f3 = dw * dds / Tr**2
    c, s = math.cos(f), math.sin(f)
    a, b, rc, rs = rp[2], rp[3], rp[6], rp[7]
    # local (a·x, b·y) of cos φ, sin φ and their derivatives (chain rule), then R(ψ)
    x, y = a * c, b * s
    W[R_R, 0], W[R_R, 1] = rc * x - rs * y, rs * x + rc * y
    x, y = a * (-s * f1), b * (c * f1)
    W[R_DR, 0], W[R_DR, 1] = rc * x - rs * y, rs * x + rc * y
    x, y = a * (-c * f1**2 - s * f2), b * (-s * f1**2 + c * f2)
    W[R_DDR, 0], W[R_DDR, 1] = rc * x - rs * y, rs * x + rc * y
    x = a * (s * f1**3 - 3 * c * f1 * f2 - s * f3)
    y = b * (-c * f1**3 - 3 * s * f1 * f2 + c * f3)
    W[R_J, 0], W[R_J, 1] = rc * x - rs * y, rs * x + rc * y
    W[R_R, 0] += rp[0]
    W[R_R, 1] += rp[1]


# -------------------------------------------------------------------------------- laws --
# Every law kernel has the signature of ``law_eval``: the command ``u`` and the law's
# ``dz`` at ``(t, q, dq, z)``; ``W`` (W_ROWS, n) holds scratch rows, ``va``, ``vb``,
# ``vc`` (n,), ``M``, ``S``, ``J``, ``Jd`` (n, n) and ``Y`` (n, r) are scratch arrays;
# ``lp`` holds the law's scalar options. A specialised loop module binds ``law_eval`` to
# the one kernel its law uses.
@_shared
def _mva(A, x, n, out):
    """out += A · x"""
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += A[i, j] * x[j]
        out[i] += acc


@_leaf
def _tracking_errors(t, q, dq, rp, n, W):
    """The reference (once per time: stages 2 and 3 share theirs) and e, ė into W."""
    if t != W[R_T, 0]:
        ref_eval(rp, n, t, W)
        W[R_T, 0] = t
    for i in range(n):
        W[R_E, i] = W[R_R, i] - q[i]
        W[R_DE, i] = W[R_DR, i] - dq[i]


@_leaf
def law_pd(lk, t, q, T, dq, z, K1, K2, K3, K4, V1, V2, mkn, pn, rp, lp, u, dz,
           W, va, vb, vc, M, S, J, Jd, Y):
    """PD family (also iterative learning): u = K_P (q_d - q) - K_D dq [+ g^(q) | + V2]."""
    n = NJ if NJ > 0 else q.shape[0]
    for i in range(n):
        u[i] = 0.0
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


@_leaf
def law_pid(lk, t, q, T, dq, z, K1, K2, K3, K4, V1, V2, mkn, pn, rp, lp, u, dz,
            W, va, vb, vc, M, S, J, Jd, Y):
    """u = K_P e + K_I z + K_D de, dz = e."""
    n = NJ if NJ > 0 else q.shape[0]
    _tracking_errors(t, q, dq, rp, n, W)
    for i in range(n):
        u[i] = 0.0
    _mva(K1, W[R_E], n, u)
    _mva(K3, z, n, u)
    _mva(K2, W[R_DE], n, u)
    for i in range(n):
        dz[i] = W[R_E, i]


@_leaf
def law_feedback_linearization(lk, t, q, T, dq, z, K1, K2, K3, K4, V1, V2, mkn, pn, rp, lp,
                               u, dz, W, va, vb, vc, M, S, J, Jd, Y):
    """u = M^(q)[ddq_d + K_P e + K_D de] + S^(q, dq) dq + g^(q) + F^_v dq."""
    n = NJ if NJ > 0 else q.shape[0]
    _tracking_errors(t, q, dq, rp, n, W)
    for i in range(n):
        u[i] = 0.0
        va[i] = W[R_DDR, i]
    _mva(K1, W[R_E], n, va)
    _mva(K2, W[R_DE], n, va)
    m_inertia(mkn, q, T, pn, M)
    _mva(M, va, n, u)
    m_coriolis_matrix(mkn, q, T, dq, pn, S)
    _mva(S, dq, n, u)
    m_gravity(mkn, q, T, pn, vb)
    m_friction(mkn, dq, pn, vc)
    for i in range(n):
        u[i] += vb[i] + vc[i]


@_leaf
def law_paden_panja(lk, t, q, T, dq, z, K1, K2, K3, K4, V1, V2, mkn, pn, rp, lp, u, dz,
                    W, va, vb, vc, M, S, J, Jd, Y):
    """u = M^ ddq_d + S^(q, dq) dq_d + g^ + F^_v dq_d + K_P e + K_D de."""
    n = NJ if NJ > 0 else q.shape[0]
    _tracking_errors(t, q, dq, rp, n, W)
    for i in range(n):
        u[i] = 0.0
        va[i] = W[R_DR, i]
    m_inertia(mkn, q, T, pn, M)
    _mva(M, W[R_DDR], n, u)
    m_coriolis_matrix(mkn, q, T, dq, pn, S)
    _mva(S, va, n, u)
    m_gravity(mkn, q, T, pn, vb)
    m_friction(mkn, va, pn, vc)
    for i in range(n):
        u[i] += vb[i] + vc[i]
    _mva(K1, W[R_E], n, u)
    _mva(K2, W[R_DE], n, u)


@_leaf
def law_slotine_li(lk, t, q, T, dq, z, K1, K2, K3, K4, V1, V2, mkn, pn, rp, lp, u, dz,
                   W, va, vb, vc, M, S, J, Jd, Y):
    """dq_r = dq_d + Λ e, ddq_r = ddq_d + Λ de, s = dq_r - dq,
    u = Y(q, dq, dq_r, ddq_r) â + K_D s, dâ = Γ Yᵀ s."""
    n = NJ if NJ > 0 else q.shape[0]
    _tracking_errors(t, q, dq, rp, n, W)
    for i in range(n):
        va[i] = W[R_DR, i]
        vb[i] = W[R_DDR, i]
    _mva(K3, W[R_E], n, va)
    _mva(K3, W[R_DE], n, vb)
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


# ---------------------------------------------------------------- Cartesian laws (§13) --
# lp = (damping threshold ε, λ_max, measure: 0 σ_min | 1 √det JJᵀ, rotating terms,
#       null space a0 = -K0 dq (K0 in K3) 0 | 1)
@_shared
def _r2_kinematics(kind, q, T, dq, p, W, J, Jd):
    """p = f(q) → W[R_P], J, J̇ (2 × 2) from the per-stage trigonometric functions."""
    l1, l2 = p[7], p[8]
    c1, s1, c12, s12 = T[0], T[1], T[4], T[5]
    w1, w12 = dq[0], dq[0] + dq[1]
    W[R_P, 0] = l1 * c1 + l2 * c12
    W[R_P, 1] = l1 * s1 + l2 * s12
    J[0, 0] = -(l1 * s1 + l2 * s12)
    J[0, 1] = -l2 * s12
    J[1, 0] = l1 * c1 + l2 * c12
    J[1, 1] = l2 * c12
    Jd[0, 0] = -(l1 * c1 * w1 + l2 * c12 * w12)
    Jd[0, 1] = -(l2 * c12 * w12)
    Jd[1, 0] = -(l1 * s1 * w1 + l2 * s12 * w12)
    Jd[1, 1] = -(l2 * s12 * w12)


@_shared
def _cart_kinematics(kind, q, T, dq, p, W, J, Jd):
    """p = q, J = I, J̇ = 0 of a Cartesian robot (the first two task coordinates used)."""
    n = q.shape[0]
    for i in range(2):
        W[R_P, i] = q[i]
        for j in range(n):
            J[i, j] = 1.0 if i == j else 0.0
            Jd[i, j] = 0.0


@_shared
def _damped_apply(J, n, lam2, det, F, W, src, dst):
    """W[dst] = Jᵀ (JJᵀ + λ²I)⁻¹ W[src] (2-vector in, n-vector out).

    Without damping at an exact singularity (det = 0) the Moore–Penrose limit of the rank-1
    Jacobian, Jᵀ b / ‖J‖²_F (0 for J = 0), as the SVD path does.
    """
    b0, b1 = W[src, 0], W[src, 1]
    if det > 0.0:
        g00, g01, g11 = 0.0, 0.0, 0.0
        for j in range(n):
            g00 += J[0, j] * J[0, j]
            g01 += J[0, j] * J[1, j]
            g11 += J[1, j] * J[1, j]
        y0 = ((g11 + lam2) * b0 - g01 * b1) / det
        y1 = ((g00 + lam2) * b1 - g01 * b0) / det
    elif F > 0.0:
        y0, y1 = b0 / F, b1 / F
    else:
        y0, y1 = 0.0, 0.0
    for j in range(n):
        W[dst, j] = J[0, j] * y0 + J[1, j] * y1


@_jit
def _cartesian_torque(lk, t, q, T, dq, K3, mkn, pn, lp, u, W, va, vb, vc, M, S, J, Jd):
    """a = J^#(p̈_cmd − J̇q̇) + (I − J^#J)a0 with the variable damping, u = M a + c + g + F q̇.

    ``W[R_ACC]`` holds p̈_cmd, ``J``, ``Jd`` and ``W[R_P]`` the kinematics.
    """
    n = NJ if NJ > 0 else q.shape[0]
    for i in range(2):
        acc = 0.0
        for j in range(n):
            acc += Jd[i, j] * dq[j]
        W[R_B, i] = W[R_ACC, i] - acc
    # singular values of the 2 × n Jacobian: σ1² + σ2² = ‖J‖²_F, σ1σ2 = √det JJᵀ
    # (Cauchy–Binet: the sum of the squared 2 × 2 minors, free of cancellation)
    F, D2 = 0.0, 0.0
    for j in range(n):
        F += J[0, j] * J[0, j] + J[1, j] * J[1, j]
        for k in range(j + 1, n):
            mnr = J[0, j] * J[1, k] - J[0, k] * J[1, j]
            D2 += mnr * mnr
    D = math.sqrt(D2)
    smax = math.sqrt(0.5 * (F + math.sqrt(max(F * F - 4.0 * D2, 0.0))))
    mu = D if lp[2] != 0.0 else (D / smax if smax > 0.0 else 0.0)
    eps = lp[0]
    lam2 = 0.0
    if eps > 0.0 and mu < eps:
        r = min(max(mu / eps, 0.0), 1.0)
        lam2 = lp[1] ** 2 * (1.0 - r**2)
    det = D2 + lam2 * F + lam2 * lam2
    _damped_apply(J, n, lam2, det, F, W, R_B, R_X)
    for i in range(n):
        va[i] = W[R_X, i]
    if lp[4] != 0.0:
        # null space: a += a0 − J^#(J a0), a0 = −K0 q̇
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += K3[i, j] * dq[j]
            vb[i] = -acc
        for i in range(2):
            acc = 0.0
            for j in range(n):
                acc += J[i, j] * vb[j]
            W[R_B, i] = acc
        _damped_apply(J, n, lam2, det, F, W, R_B, R_Y)
        for i in range(n):
            va[i] += vb[i] - W[R_Y, i]
    for i in range(n):
        u[i] = 0.0
    m_inertia(mkn, q, T, pn, M)
    _mva(M, va, n, u)
    m_coriolis_matrix(mkn, q, T, dq, pn, S)
    _mva(S, dq, n, u)
    m_gravity(mkn, q, T, pn, vb)
    m_friction(mkn, dq, pn, vc)
    for i in range(n):
        u[i] += vb[i] + vc[i]


@_leaf
def law_cartesian_feedback_linearization(lk, t, q, T, dq, z, K1, K2, K3, K4, V1, V2, mkn, pn,
                                         rp, lp, u, dz, W, va, vb, vc, M, S, J, Jd, Y):
    """p̈_cmd = p̈_d + K_D(ṗ_d − ṗ) + K_P(p_d − p), then :func:`_cartesian_torque`."""
    n = NJ if NJ > 0 else q.shape[0]
    if t != W[R_T, 0]:
        ref_eval(rp, 2, t, W)
        W[R_T, 0] = t
    m_kinematics(mkn, q, T, dq, pn, W, J, Jd)
    for i in range(2):
        acc = 0.0
        for j in range(n):
            acc += J[i, j] * dq[j]
        W[R_DP, i] = acc
    for i in range(2):
        W[R_E, i] = W[R_R, i] - W[R_P, i]
        W[R_DE, i] = W[R_DR, i] - W[R_DP, i]
    for i in range(2):
        a1 = K2[i, 0] * W[R_DE, 0] + K2[i, 1] * W[R_DE, 1]
        a2 = K1[i, 0] * W[R_E, 0] + K1[i, 1] * W[R_E, 1]
        W[R_ACC, i] = W[R_DDR, i] + a1 + a2
    _cartesian_torque(lk, t, q, T, dq, K3, mkn, pn, lp, u, W, va, vb, vc, M, S, J, Jd)


@_leaf
def law_task_frame(lk, t, q, T, dq, z, K1, K2, K3, K4, V1, V2, mkn, pn, rp, lp, u, dz,
                   W, va, vb, vc, M, S, J, Jd, Y):
    """p̈_cmd = p̈_d + R[K_D,t ė_t + K_P,t e_t + 2Ṙᵀė + R̈ᵀe] in the path frame R(θ_t)."""
    n = NJ if NJ > 0 else q.shape[0]
    if t != W[R_T, 0]:
        ref_eval(rp, 2, t, W)
        W[R_T, 0] = t
    m_kinematics(mkn, q, T, dq, pn, W, J, Jd)
    for i in range(2):
        acc = 0.0
        for j in range(n):
            acc += J[i, j] * dq[j]
        W[R_DP, i] = acc
    if lp[5] != 0.0:  # a segment: the fixed frame of its direction
        th = lp[6]
        dth, ddth = 0.0, 0.0
    else:  # θ_t = atan2(ẏ_d, ẋ_d) and its derivatives (corrections §13)
        vx, vy = W[R_DR, 0], W[R_DR, 1]
        ax, ay = W[R_DDR, 0], W[R_DDR, 1]
        jx, jy = W[R_J, 0], W[R_J, 1]
        v2 = vx**2 + vy**2
        th = math.atan2(vy, vx)
        dth = (vx * ay - vy * ax) / v2
        ddth = (vx * jy - vy * jx) / v2 - 2.0 * dth * (vx * ax + vy * ay) / v2
    c, s = math.cos(th), math.sin(th)
    # R = [[c, −s], [s, c]], RE = [[−s, −c], [c, −s]], Ṙ = θ̇ RE, R̈ = θ̈ RE − θ̇² R
    r00, r01, r10, r11 = c, -s, s, c
    d00, d01, d10, d11 = dth * -s, dth * -c, dth * c, dth * -s
    w2 = dth**2
    e00, e01 = ddth * -s - w2 * c, ddth * -c - w2 * -s
    e10, e11 = ddth * c - w2 * s, ddth * -s - w2 * c
    ex, ey = W[R_R, 0] - W[R_P, 0], W[R_R, 1] - W[R_P, 1]
    dex, dey = W[R_DR, 0] - W[R_DP, 0], W[R_DR, 1] - W[R_DP, 1]
    et0, et1 = r00 * ex + r10 * ey, r01 * ex + r11 * ey
    det0 = (r00 * dex + r10 * dey) + (d00 * ex + d10 * ey)
    det1 = (r01 * dex + r11 * dey) + (d01 * ex + d11 * ey)
    in0 = (K2[0, 0] * det0 + K2[0, 1] * det1) + (K1[0, 0] * et0 + K1[0, 1] * et1)
    in1 = (K2[1, 0] * det0 + K2[1, 1] * det1) + (K1[1, 0] * et0 + K1[1, 1] * et1)
    if lp[3] != 0.0:
        in0 = in0 + 2.0 * (d00 * dex + d10 * dey) + (e00 * ex + e10 * ey)
        in1 = in1 + 2.0 * (d01 * dex + d11 * dey) + (e01 * ex + e11 * ey)
    W[R_ACC, 0] = W[R_DDR, 0] + (r00 * in0 + r01 * in1)
    W[R_ACC, 1] = W[R_DDR, 1] + (r10 * in0 + r11 * in1)
    _cartesian_torque(lk, t, q, T, dq, K3, mkn, pn, lp, u, W, va, vb, vc, M, S, J, Jd)


# ---------------------------------------------------------------------- the fused loop --
@_shared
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


def scratch(n, nx, nr):
    """The work arrays of one thread of :func:`run_batch` (allocated once per thread)."""
    nz = nx - 2 * n
    e = np.empty
    return (e(nx), e(nx), e((4, nx)), e(n), e(n), e(n), e(nz), e(nz), e(n), e(n),
            np.full((W_ROWS, n), np.nan), np.zeros(n), np.zeros(n), np.zeros(n),
            np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n)),
            np.zeros((n, max(nr, 1))), np.zeros(T_PA + 2 * n))


@_batch
def run_batch(b0, b1, t, n, mk, p, lk, K1, K2, K3, K4, V1, V2, mkn, pn, rp, lp, dist, share,
              sb, tb, X, U, status, fail, x, xs, kk, u, q, dq, z, dz, tau, ddq,
              W, va, vb, vc, M, S, J, Jd, Y, T):
    """Integrate the members ``b0 … b1-1`` with RK4 on the grid ``t``; write ``X``, ``U``.

    ``X`` (B, T, nx) and ``U`` (B, T, n) are member-major, so a member writes contiguous
    memory (time-major writes would touch a new cache line and page at every step).

    On a bad sample (non-finite, ``|q|, |dq| > sb``, ``|u| > tb``) a member stops and
    ``status[b]``/``fail[b]`` say what happened at which sample. The work arrays
    (:func:`scratch`) come from the caller, so the loop allocates nothing and runs without
    reference counting and without the GIL: parallelism across cores comes from Python
    threads running disjoint ranges (:mod:`roboctrl.simulation.compiled` splits the batch),
    which compiles far faster than a ``parallel=True`` loop. The four RK4 stages run in
    one loop with the vector field written out in place.
    """
    if NJ > 0:
        n = NJ
    nx = X.shape[2]
    nz = nx - 2 * n
    steps = t.shape[0] - 1
    h = t[steps] / steps
    hh = 0.5 * h
    h6 = h / 6.0
    for b in range(b0, b1):
        Kb1, Kb2, Kb3, Kb4 = K1[b], K2[b], K3[b], K4[b]
        Vb1, Vb2, db = V1[b], V2[b], dist[b]
        for i in range(nx):
            x[i] = X[b, 0, i]
        W[R_T, 0] = math.nan
        status[b] = OK
        fail[b] = -1
        for k in range(steps + 1):
            tk = t[k]
            last = k == steps
            stop = False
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
                if USES_TRIG:
                    r2_trig(q, T)
                law_eval(lk, ts, q, T, dq, z, Kb1, Kb2, Kb3, Kb4, Vb1, Vb2, mkn, pn, rp, lp,
                         u, dz, W, va, vb, vc, M, S, J, Jd, Y)
                if st == 0:
                    for i in range(n):
                        U[b, k, i] = u[i]
                    if _bad(x, u, n, sb, tb):
                        status[b] = BAD_SAMPLE
                        fail[b] = k
                        stop = True
                        break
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
            if stop or last:
                break
            finite = True
            for i in range(nx):
                x[i] = x[i] + h6 * (kk[0, i] + 2.0 * (kk[1, i] + kk[2, i]) + kk[3, i])
                X[b, k + 1, i] = x[i]
                if not math.isfinite(x[i]):
                    finite = False
            if not finite:
                status[b] = NONFINITE_STEP
                fail[b] = k + 1
                break


# ------------------------------------------------------------- the 2R lane loop (SIMD) --
# A batch of 2R closed loops runs best with its members side by side: the stage of every
# member of a block of LANES is computed in one loop over the members, with the state,
# stage derivatives and gains in rows indexed by the member (structure of arrays), so
# LLVM vectorises that loop (4 members per AVX2 instruction). Its body calls no function:
# the law and the model are inlined scalar code, and the sine and cosine of the joint
# angles come from :func:`lane_sincos` (vectorisable arithmetic; libm's sin and cos are
# calls that stop the vectoriser). The reference is the same for every member, so it is
# evaluated once per stage time, outside the member loop.
def _pio2_split():
    """π/2 = P1 + P2 + P3 with P1, P2 of 33 significant bits, so k·P1 and k·P2 are exact
    for |k| < 2²⁰ (Cody–Waite reduction, exact for |x| < LANE_ANGLE_MAX)."""
    from fractions import Fraction

    pi = Fraction("3.14159265358979323846264338327950288419716939937510582097494459230781"
                  "640628620899862803482534211706798214808651")

    def head(x, bits):
        e = math.frexp(float(x))[1]
        scale = Fraction(2) ** (bits - e)
        return Fraction(int(x * scale)) / scale

    rest = pi / 2
    p1 = head(rest, 33)
    rest -= p1
    p2 = head(rest, 33)
    return float(p1), float(p2), float(rest - p2)


PIO2_1, PIO2_2, PIO2_3 = _pio2_split()
TWO_OVER_PI = 2.0 / math.pi
LANE_ANGLE_MAX = 1.6e6  # |x| below which the reduction of lane_sincos is exact
LANES = 32  # members per block of the lane loop
LANE_LAWS = (LAW_PD, LAW_PD_GCANCEL, LAW_PD_GCOMP, LAW_PID, LAW_FEEDBACK_LIN, LAW_PADEN_PANJA)
# rows of the per-member parameter array G (NG, B) of the lane loop
G_KP, G_KD, G_K3, G_V1, G_V2, G_DIST = 0, 4, 8, 12, 14, 16
NG = 18


@_leaf
def lane_sincos(x):
    """``(sin x, cos x)`` by arithmetic only, to ≈ 1 ulp for |x| < LANE_ANGLE_MAX.

    x = kπ/2 + r with |r| ≤ π/4 (three-part π/2), then the Taylor series of sin r to r¹⁷ and
    of cos r to r¹⁸ (remainders below |r|¹⁹/19! < 1e-19), and the quadrant k mod 4.
    """
    k = np.floor(x * TWO_OVER_PI + 0.5)
    r = ((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_3
    z = r * r
    s = r * (1.0 + z * (-1.0 / 6.0 + z * (1.0 / 120.0 + z * (-1.0 / 5040.0 + z * (
        1.0 / 362880.0 + z * (-1.0 / 39916800.0 + z * (1.0 / 6227020800.0 + z * (
            -1.0 / 1307674368000.0 + z * (1.0 / 355687428096000.0)))))))))
    c = 1.0 + z * (-0.5 + z * (1.0 / 24.0 + z * (-1.0 / 720.0 + z * (1.0 / 40320.0 + z * (
        -1.0 / 3628800.0 + z * (1.0 / 479001600.0 + z * (-1.0 / 87178291200.0 + z * (
            1.0 / 20922789888000.0 + z * (-1.0 / 6402373705728000.0)))))))))
    j = np.int64(k) & 3
    if j & 1:
        s, c = c, -s
    if j & 2:
        s, c = -s, -c
    return s, c


@_leaf
def lane_law_2r(lk, GB, j, r1, r2, dr1, dr2, ddr1, ddr2, q1, q2, v1, v2, z1, z2,
                c1, c2, s2, c12, n1, n2, n3, n4, n5, n6, n7):
    """``(u1, u2, dz1, dz2)`` of the joint-space law ``lk`` on the 2R, scalar (one member).

    The same laws as :func:`law_pd`, :func:`law_pid`, :func:`law_feedback_linearization`
    and :func:`law_paden_panja`; lane ``j``'s gains and vectors are rows ``G_*`` of the
    gain block of ``WK``; ``n1 … n7`` = (a1 … a5, fv1, fv2) of the nominal model; the
    reference ``(r, ṙ, r̈)`` is shared.
    """
    k11, k12, k21, k22 = GB[0 * LANES + j], GB[1 * LANES + j], GB[2 * LANES + j], GB[3 * LANES + j]
    d11, d12, d21, d22 = GB[4 * LANES + j], GB[5 * LANES + j], GB[6 * LANES + j], GB[7 * LANES + j]
    dz1, dz2 = 0.0, 0.0
    if lk == LAW_PD or lk == LAW_PD_GCANCEL or lk == LAW_PD_GCOMP:
        e1, e2 = GB[(G_V1) * LANES + j] - q1, GB[(G_V1 + 1) * LANES + j] - q2
        u1 = (k11 * e1 + k12 * e2) - (d11 * v1 + d12 * v2)
        u2 = (k21 * e1 + k22 * e2) - (d21 * v1 + d22 * v2)
        if lk == LAW_PD_GCANCEL:
            u1 += n4 * c1 + n5 * c12
            u2 += n5 * c12
        elif lk == LAW_PD_GCOMP:
            u1 += GB[(G_V2) * LANES + j]
            u2 += GB[(G_V2 + 1) * LANES + j]
        return u1, u2, dz1, dz2
    e1, e2 = r1 - q1, r2 - q2
    de1, de2 = dr1 - v1, dr2 - v2
    if lk == LAW_PID:
        i11, i12, i21, i22 = GB[8 * LANES + j], GB[9 * LANES + j], GB[10 * LANES + j], GB[11 * LANES + j]
        u1 = (k11 * e1 + k12 * e2) + (i11 * z1 + i12 * z2) + (d11 * de1 + d12 * de2)
        u2 = (k21 * e1 + k22 * e2) + (i21 * z1 + i22 * z2) + (d21 * de1 + d22 * de2)
        return u1, u2, e1, e2
    m11 = n1 + 2.0 * n2 * c2
    m12 = n3 + n2 * c2
    m22 = n3
    h = n2 * s2
    g1 = n4 * c1 + n5 * c12
    g2 = n5 * c12
    if lk == LAW_FEEDBACK_LIN:
        # u = M^[q̈_d + K_P e + K_D ė] + S^(q, q̇) q̇ + g^ + F^_v q̇
        a1 = (ddr1 + (k11 * e1 + k12 * e2)) + (d11 * de1 + d12 * de2)
        a2 = (ddr2 + (k21 * e1 + k22 * e2)) + (d21 * de1 + d22 * de2)
        u1 = (m11 * a1 + m12 * a2) + (-h * v2 * v1 - h * (v1 + v2) * v2) + g1 + n6 * v1
        u2 = (m12 * a1 + m22 * a2) + h * v1 * v1 + g2 + n7 * v2
        return u1, u2, dz1, dz2
    # Paden–Panja: u = M^ q̈_d + S^(q, q̇) q̇_d + g^ + F^_v q̇_d + K_P e + K_D ė
    u1 = (m11 * ddr1 + m12 * ddr2) + (-h * v2 * dr1 - h * (v1 + v2) * dr2) + g1 + n6 * dr1
    u2 = (m12 * ddr1 + m22 * ddr2) + h * v1 * dr1 + g2 + n7 * dr2
    u1 += (k11 * e1 + k12 * e2) + (d11 * de1 + d12 * de2)
    u2 += (k21 * e1 + k22 * e2) + (d21 * de1 + d22 * de2)
    return u1, u2, dz1, dz2


@_shared
def ref_none(rp, n, t, W):
    for i in range(n):
        W[R_R, i] = 0.0
        W[R_DR, i] = 0.0
        W[R_DDR, i] = 0.0


def lane_scratch():
    """The work arrays of one thread of :func:`run_lanes`, flat with the lane last (entry
    ``r·LANES + j`` of row ``r``, so the rows are a constant distance apart for LLVM): the
    state of the lanes of a block (6 rows), per RK4 stage its derivatives and u (4 × 8
    rows), the gains (NG rows); and the reference rows."""
    return (np.zeros(6 * LANES), np.zeros((4, 8 * LANES)), np.zeros(NG * LANES),
            np.full((W_ROWS, 2), np.nan))


@_batch
def run_lanes(b0, b1, t, p, pn, rp, G, sb, tb, X, U, status, fail, XS, KK, GB, W):
    """Integrate the 2R members ``b0 … b1-1`` with RK4, LANES at a time; write ``X``, ``U``.

    The same closed loop, checks and status codes as :func:`run_batch`, for the 2R with a
    joint-space law (``LANE_LK``, state size ``LANE_NZ``), with ``X`` (T, B, nx) and ``U``
    (T, B, 2) time-major (a block writes contiguous rows). A stage of all LANES lanes of a
    block is one loop of fixed length over the lanes that reads the state, the previous
    stage and the gains and writes only its own stage row, which LLVM vectorises; a block
    with fewer members fills its spare lanes with copies of its first member and discards
    them. Each member's arithmetic is the same in any lane. A member that fails keeps
    being integrated with its block (its status and sample are those of the first
    failure; its data after that sample are meaningless); a block whose members have all
    failed stops.
    """
    nx = 4 + LANE_NZ
    steps = t.shape[0] - 1
    h = t[steps] / steps
    hh = 0.5 * h
    h6 = h / 6.0
    a1, a2, a3, a4, a5, f1, f2 = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    n1, n2, n3, n4, n5, n6, n7 = pn[0], pn[1], pn[2], pn[3], pn[4], pn[5], pn[6]
    lk = LANE_LK
    for blk in range(b0, b1, LANES):
        L = min(LANES, b1 - blk)
        # the lanes computed: L rounded up to the vector width (a lone member costs one
        # vector iteration, not LANES)
        NL = min(LANES, (L + 3) // 4 * 4)
        for j in range(LANES):
            b = blk + (j if j < L else 0)
            if j < L:
                status[b] = OK
                fail[b] = -1
            for i in range(nx):
                XS[i * LANES + j] = X[0, b, i]
            for st in range(4):
                for i in range(8):
                    KK[st, i * LANES + j] = 0.0
            for r in range(NG):
                GB[r * LANES + j] = G[r, b]
        alive = L
        for k in range(steps + 1):
            tk = t[k]
            last = k == steps
            for st in range(1 if last else 4):
                if st == 0:
                    ts, c, sp = tk, 0.0, 3
                elif st == 3:
                    ts, c, sp = tk + h, h, 2
                else:
                    ts, c, sp = tk + hh, hh, st - 1
                if st != 2:
                    ref_eval(rp, 2, ts, W)
                r1, r2, dr1, dr2 = W[R_R, 0], W[R_R, 1], W[R_DR, 0], W[R_DR, 1]
                ddr1, ddr2 = W[R_DDR, 0], W[R_DDR, 1]
                KR = KK[sp]
                KW = KK[st]
                # the stage of every lane of the block: one vectorised loop
                for j in range(NL):
                    q1 = XS[j] + c * KR[j]
                    q2 = XS[LANES + j] + c * KR[LANES + j]
                    v1 = XS[2 * LANES + j] + c * KR[2 * LANES + j]
                    v2 = XS[3 * LANES + j] + c * KR[3 * LANES + j]
                    z1, z2 = 0.0, 0.0
                    if LANE_NZ > 0:
                        z1 = XS[4 * LANES + j] + c * KR[4 * LANES + j]
                        z2 = XS[5 * LANES + j] + c * KR[5 * LANES + j]
                    s1, c1 = lane_sincos(q1)
                    s2, c2 = lane_sincos(q2)
                    c12 = c1 * c2 - s1 * s2
                    u1, u2, dz1, dz2 = lane_law_2r(lk, GB, j, r1, r2, dr1, dr2, ddr1, ddr2,
                                                   q1, q2, v1, v2, z1, z2, c1, c2, s2, c12,
                                                   n1, n2, n3, n4, n5, n6, n7)
                    w1, w2 = r2_accel(
                        u1 + GB[G_DIST * LANES + j], u2 + GB[(G_DIST + 1) * LANES + j], v1, v2,
                        c1, c2, s2, c12, a1, a2, a3, a4, a5, f1, f2)
                    KW[j] = v1
                    KW[LANES + j] = v2
                    KW[2 * LANES + j] = w1
                    KW[3 * LANES + j] = w2
                    if LANE_NZ > 0:
                        KW[4 * LANES + j] = dz1
                        KW[5 * LANES + j] = dz2
                    KW[6 * LANES + j] = u1
                    KW[7 * LANES + j] = u2
                if st == 0:
                    # the sample: u, and its check (q, q̇ within ±sb — false for NaN —, z
                    # and u finite, |u| ≤ tb), outside the vectorised loop (a branch there
                    # stops the vectoriser)
                    for j in range(L):
                        u1, u2 = KW[6 * LANES + j], KW[7 * LANES + j]
                        U[k, blk + j, 0] = u1
                        U[k, blk + j, 1] = u2
                        good = abs(u1) <= tb and abs(u2) <= tb and abs(u1) < math.inf \
                            and abs(u2) < math.inf
                        for i in range(nx):
                            x = XS[i * LANES + j]
                            good = good and (abs(x) <= sb if i < 4 else abs(x) < math.inf)
                        if not good and status[blk + j] == OK:
                            status[blk + j] = BAD_SAMPLE
                            fail[blk + j] = k
                            alive -= 1
            if last or alive == 0:
                break
            K0, K1, K2, K3 = KK[0], KK[1], KK[2], KK[3]
            for i in range(nx):
                for j in range(NL):
                    o = i * LANES + j
                    XS[o] = XS[o] + h6 * (K0[o] + 2.0 * (K1[o] + K2[o]) + K3[o])
            for j in range(L):
                good = True
                for i in range(nx):
                    x = XS[i * LANES + j]
                    X[k + 1, blk + j, i] = x
                    good = good and abs(x) < math.inf
                if not good and status[blk + j] == OK:
                    status[blk + j] = NONFINITE_STEP
                    fail[blk + j] = k + 1
                    alive -= 1
            if alive == 0:
                break


# The names each specialised loop module binds (placeholders here: this module is the
# source library of the loops; its own loop functions are never compiled).
law_eval = ref_eval = m_inertia = m_coriolis_matrix = m_gravity = m_friction = None
m_regressor = m_kinematics = m_forward_dynamics = None
USES_TRIG = True
LANE_LK = LAW_FEEDBACK_LIN  # the law of a lane loop
LANE_NZ = 0  # its state size (2 for the PID)
NJ = 0  # the number of joints when the loop's robot fixes it (0: from the arrays)


# ----------------------------------------------------------------- model registration --
def model_code(model) -> int | None:
    """The integer code of a model with built-in kernels, or ``None``."""
    from ..models.linear import CartesianRobot
    from ..models.planar import PlanarArm
    from ..models.planar2r import Planar2R

    if type(model) is Planar2R:
        return MODEL_2R
    if type(model) is PlanarArm:
        return MODEL_PLANAR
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
    if code == MODEL_PLANAR:
        c = model._cache
        return np.concatenate([[model.g0], c["lv"], c["beta"], c["fv"], c["A"].ravel()])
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
    if code is None or code == MODEL_GENERATED:
        raise TypeError(f"model: no compiled kernels for {type(model).__name__}")
    if code == MODEL_PLANAR:
        return _planar_kernels(model.n), model_parameters(model)
    prefix = "r2_" if code == MODEL_2R else "cart_"
    names = ("inertia", "coriolis_matrix", "gravity", "friction", "forward_kinematics",
             "jacobian", "jacobian_dot", "regressor", "forward_dynamics")
    mod = globals()
    return {k: mod[prefix + k].py_func for k in names}, model_parameters(model)


def _planar_kernels(n):
    """Plain-Python contract kernels of a PlanarArm (no regressor kernel)."""
    T = np.zeros(T_PA + 2 * n)
    W = np.zeros((W_ROWS, max(n, 2)))
    pa = {k: globals()["_pa_" + k].py_func for k in
          ("inertia", "coriolis_matrix", "gravity", "friction", "kinematics",
           "forward_dynamics")}

    def kin(q, dq, p):
        J, Jd = np.zeros((n, n)), np.zeros((n, n))
        pa["kinematics"](MODEL_PLANAR, q, T, dq, p, W, J, Jd)
        return W[R_P, :2].copy(), J[:2], Jd[:2]

    def fk(q, p, out):
        out[:] = kin(q, np.zeros(n), p)[0]

    def jac(q, p, out):
        out[:] = kin(q, np.zeros(n), p)[1]

    def jacdot(q, dq, p, out):
        out[:] = kin(q, dq, p)[2]

    def fd(q, dq, tau, p, out):
        M, S = np.zeros((n, n)), np.zeros((n, n))
        pa["forward_dynamics"](MODEL_PLANAR, 0, q, T, dq, tau, p, out, M, S, np.zeros(n),
                               np.zeros(n), np.zeros(n))

    return {"inertia": lambda q, p, out: pa["inertia"](MODEL_PLANAR, q, T, p, out),
            "coriolis_matrix": lambda q, dq, p, out: pa["coriolis_matrix"](MODEL_PLANAR, q, T,
                                                                           dq, p, out),
            "gravity": lambda q, p, out: pa["gravity"](MODEL_PLANAR, q, T, p, out),
            "friction": lambda dq, p, out: pa["friction"](MODEL_PLANAR, dq, p, out),
            "forward_kinematics": fk, "jacobian": jac, "jacobian_dot": jacdot,
            "forward_dynamics": fd}


# ------------------------------------------------------------- specialised loop modules --
# The loop of one closed loop is compiled for its combination of parts only: a module
# generated from the sources above, with ``law_eval``, ``ref_eval`` and the model dispatch
# bound to the kernels that loop uses, written into the cache directory and compiled with
# ``cache=True``. numba compiles lazily, so the unused kernels in the module cost nothing;
# a first call compiles one law, one reference and one or two models (≈ 1–3 s), and every
# later process loads it from the disk cache. One compiled loop serves every parameter set
# and batch of its combination.
_SHARED = ("r2_trig", "_r2_inertia", "_r2_coriolis_matrix", "_r2_gravity", "_r2_regressor",
           "_r2_forward_dynamics", "_r2_friction", "_cart_inertia", "_cart_coriolis_matrix",
           "_cart_gravity", "_cart_friction", "_cart_regressor", "_cart_forward_dynamics",
           "_horner", "ref_constant", "ref_polynomial", "ref_sinusoid", "ref_ellipse",
           "_mva", "_r2_kinematics", "_cart_kinematics", "_damped_apply", "_bad", "_pa_trig",
           "_suffix2", "_pa_inertia", "_pa_coriolis_matrix", "_pa_gravity", "_pa_friction",
           "_pa_kinematics", "_chol_solve", "_pa_forward_dynamics", "ref_none",
           "lane_sincos", "lane_law_2r", "r2_accel")
# the kernels that call the per-loop bindings, so each loop module compiles its own
_LIBRARY = ("_tracking_errors", "law_pd", "law_pid", "law_feedback_linearization",
            "law_paden_panja", "law_slotine_li", "_cartesian_torque",
            "law_cartesian_feedback_linearization", "law_task_frame", "run_batch", "run_lanes")

LAW_KERNELS = {LAW_PD: "law_pd", LAW_PD_GCANCEL: "law_pd", LAW_PD_GCOMP: "law_pd",
               LAW_PID: "law_pid", LAW_FEEDBACK_LIN: "law_feedback_linearization",
               LAW_PADEN_PANJA: "law_paden_panja", LAW_SLOTINE_LI: "law_slotine_li",
               LAW_CARTESIAN_FL: "law_cartesian_feedback_linearization",
               LAW_TASK_FRAME: "law_task_frame"}
REF_KERNELS = {REF_CONSTANT: "ref_constant", REF_POLYNOMIAL: "ref_polynomial",
               REF_SINUSOID: "ref_sinusoid", REF_ELLIPSE: "ref_ellipse"}

_GENERATED_DISPATCH = r"""
_s_inertia = _jit(_sym.k_inertia)
_s_coriolis_matrix = _jit(_sym.k_coriolis_matrix)
_s_gravity = _jit(_sym.k_gravity)
_s_friction = _jit(_sym.k_friction)
_s_regressor = _jit(_sym.k_regressor)


@_jit
def m_inertia(kind, q, T, p, out):
    _s_inertia(q, p, out)


@_jit
def m_coriolis_matrix(kind, q, T, dq, p, out):
    _s_coriolis_matrix(q, dq, p, out)


@_jit
def m_gravity(kind, q, T, p, out):
    _s_gravity(q, p, out)


@_jit
def m_friction(kind, dq, p, out):
    _s_friction(dq, p, out)


@_jit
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
    _chol_solve(M, out, n)
"""

_HEADER = '''\
import math

import numpy as np
from numba import njit

from roboctrl.simulation.kernels import {consts}
from roboctrl.simulation.kernels import {shared}
from roboctrl.simulation.kernels import _import_file

_jit = njit(cache=True, error_model="numpy", _nrt=False)
_alloc_nogil = njit(cache=True, error_model="numpy", nogil=True)
_leaf = njit(cache=True, error_model="numpy", _nrt=False, inline="always")
_batch = njit(cache=True, error_model="numpy", _nrt=False, nogil=True)
'''

_SYM_IMPORT = '''\
import importlib.util
import sys

_spec = importlib.util.spec_from_file_location({name!r}, {path!r})
_sym = sys.modules.get(_spec.name)
if _sym is None:
    _sym = importlib.util.module_from_spec(_spec)
    sys.modules[_spec.name] = _sym  # numba's cache re-imports it by name
    _spec.loader.exec_module(_sym)
'''

# a loop of a generated model binds the dispatch of that model's kernel module (compiled
# once per model structure, shared by all its loops)
_SYMK_BIND = '''\
_sym = _import_file({name!r}, {path!r})
m_inertia = _sym.m_inertia
m_coriolis_matrix = _sym.m_coriolis_matrix
m_gravity = _sym.m_gravity
m_friction = _sym.m_friction
m_regressor = _sym.m_regressor
m_forward_dynamics = _sym.m_forward_dynamics
'''


def _import_file(name, path):
    """Import the module file ``path`` as ``name`` (once; numba's cache re-imports by name)."""
    import importlib.util
    import sys

    mod = sys.modules.get(name)
    if mod is None:
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return mod

_LOOP_MODULES: dict = {}


def cache_dir():
    """Where the loop modules are written: ``$ROBOCTRL_CACHE/loops`` (default
    ``~/.cache/roboctrl/loops``), or a per-user temporary directory when that is not
    writable."""
    import os
    import tempfile
    from pathlib import Path

    base = Path(os.environ.get("ROBOCTRL_CACHE") or Path.home() / ".cache" / "roboctrl")
    user = getattr(os, "getuid", lambda: "user")()
    for d in (base / "loops", Path(tempfile.gettempdir()) / f"roboctrl-{user}" / "loops"):
        try:
            d.mkdir(parents=True, exist_ok=True)
            if os.access(d, os.W_OK):
                return d
        except OSError:
            continue
    raise OSError("no writable directory for the compiled loops (set ROBOCTRL_CACHE)")


# this file's text as it was imported (a file changed under a running process must not mix
# versions into a loop module)
with open(__file__, encoding="utf-8") as _fh:
    _SOURCE = _fh.read()


def _source_of(fn) -> str:
    """The source of a function of this module, from its text as imported."""
    import inspect

    lines = _SOURCE.splitlines(keepends=True)
    return "".join(inspect.getblock(lines[fn.__code__.co_firstlineno - 1:]))


def loop_source(mk, mkn, lk, rk, sym=None) -> str:
    """The source of the loop module of robot kind ``mk``, nominal kind ``mkn`` (-1: the
    law has none), law code ``lk`` and reference code ``rk`` (-1: none); ``sym`` is the
    generated module of a generated model."""
    from pathlib import Path

    g = globals()
    consts = sorted(k for k, v in g.items()
                    if k.isupper() and isinstance(v, int) and not isinstance(v, bool)
                    and not k.startswith("_"))
    parts = [_HEADER.format(consts=", ".join(consts), shared=", ".join(_SHARED))]
    if mk == MODEL_GENERATED:
        symk = _write_module(Path(sym.__file__).parent, "roboctrl_symk", "\n\n".join([
            _HEADER.format(consts=", ".join(consts), shared=", ".join(_SHARED)),
            _SYM_IMPORT.format(name=sym.__name__, path=str(sym.__file__)),
            _GENERATED_DISPATCH]), Path(sym.__file__).read_text())
        parts.append(_SYMK_BIND.format(name=symk.stem, path=str(symk)))
    parts += [_source_of(g[name].py_func) for name in _LIBRARY]
    if mk != MODEL_GENERATED:
        parts += [_ROBOT_DISPATCH[mk], _NOMINAL_DISPATCH[mkn if mkn >= 0 else mk]]
    trig = MODEL_2R in (mk, mkn)
    # a 2R loop knows its joint count at compile time: LLVM unrolls the 2 × 2 loops (≈ 18 %
    # less time per step)
    parts.append(f"USES_TRIG = {trig}\nNJ = {2 if mk == MODEL_2R else 0}\n"
                 f"LANE_LK = {lk}\nLANE_NZ = {2 if lk == LAW_PID else 0}\n"
                 f"law_eval = {LAW_KERNELS[lk]}\n"
                 f"ref_eval = {REF_KERNELS.get(rk, 'ref_none')}\n")
    return "\n\n".join(parts)


def _write_module(where, prefix, src, extra=""):
    """Write ``src`` to ``where/<prefix>_<hash>.py`` once (atomically); return the path.

    The hash covers this file too: a loop module inlines the shared kernels it imports
    from here, and numba's cache of a module checks only that module's own file, so a
    changed shared kernel must give new module names (else stale machine code loads)."""
    import hashlib
    import os
    import tempfile

    key = hashlib.sha1((src + extra + _SOURCE).encode()).hexdigest()[:16]
    path = where / f"{prefix}_{key}.py"
    if not path.exists():
        fd, tmp = tempfile.mkstemp(dir=where, suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            fh.write('"""Generated by roboctrl.simulation.kernels; do not edit."""\n' + src)
        os.replace(tmp, path)
    return path


def loop_module(mk, mkn, lk, rk, sym=None):
    """The compiled-loop module of one combination (written once, compiled lazily, cached)."""
    from pathlib import Path

    memo = (mk, mkn, lk, rk, None if sym is None else (sym.__name__, sym.__file__))
    mod = _LOOP_MODULES.get(memo)
    if mod is None:
        src = loop_source(mk, mkn, lk, rk, sym)
        where = cache_dir() if sym is None else Path(sym.__file__).parent
        path = _write_module(where, "roboctrl_loop", src)
        mod = _LOOP_MODULES[memo] = _import_file(path.stem, str(path))
    return mod
