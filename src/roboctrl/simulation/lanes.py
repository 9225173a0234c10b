"""The 2R lane loop: the members of a batch side by side in SIMD lanes (the one exception).

Why this module restates laws: a batch of planar 2R closed loops runs best with its
members side by side. The stage of every member of a block of :data:`LANES` is computed
in one loop over the members, with the state, stage derivatives and gains in rows indexed
by the member (structure of arrays), so LLVM vectorises that loop (4 members per AVX2
instruction; measured 45 ns per member-step against 284 ns in the member loop of
:mod:`roboctrl.simulation.loop`). The vectoriser needs a body without calls and without
arrays of a law's own layout, so the joint-space laws are written here once more as
scalar 2R code (:func:`lane_law`), selected by their :class:`~roboctrl.kernel.LaneForm`;
the 2R dynamics are the model's own scalar body (:func:`roboctrl.models.planar2r.accel`),
and the sine and cosine come from :func:`lane_sincos` (vectorisable arithmetic; libm's are
calls that stop the vectoriser). Tests run every lane law against the numpy path and the
member loop, which keeps the two forms consistent. The reference is the same for every
member, so it is evaluated outside the member loop, into windows of samples at the stage
times (:func:`reference_window`, called through a pointer): one lane loop is compiled per
law kind, whatever the reference.
"""

from __future__ import annotations

import functools
import math
import platform
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from ..kernel import LawKernel, ModelKernel, _copy, cached_jit, jit, kernel_key, memo, pointer, signatures
from ..models.planar2r import accel
from .loop import BAD_SAMPLE, CONTRACT, NONFINITE_STEP, OK, drive, grid, rows

if TYPE_CHECKING:
    from .result import Reduction

__all__ = ["LANES", "LANE_ANGLE_MAX", "lane_sincos", "accepts", "run"]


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
LANES = 64  # members per block of the lane loop (64: a block's per-step costs spread over
# twice the members of 32, W3 3–6 % faster; a block runs on one thread, so a batch uses
# min(⌈B / 64⌉, threads) of them)
KINDS = ("pd", "pd+g", "pid", "feedback_linearization", "paden_panja")
# rows of the per-member parameter array G (NG, B): Kp, Kd, K3 (row-major), v1, v2, dist
G_KP, G_KD, G_K3, G_V1, G_V2, G_DIST = 0, 4, 8, 12, 14, 16
NG = 18


# minimax polynomials of sin and cos on |r| ≤ π/4 (fdlibm's k_sin.c and k_cos.c, Sun
# Microsystems 1993; approximation error below 2⁻⁵⁸): sin r ≈ r + r³ (S1 + S2 r² + … + S6 r¹⁰),
# cos r ≈ 1 − r²/2 + r⁴ (C1 + C2 r² + … + C6 r¹⁰)
S1, S2, S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
S4, S5, S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
C1, C2, C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
C4, C5, C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


def _lane_sincos(x):
    """``(sin x, cos x)`` by arithmetic only, within 4 ulp of libm for |x| < LANE_ANGLE_MAX
    (≤ 2 ulp but near the zeros, where the reduction's last rounding shows).

    x = kπ/2 + r with |r| ≤ π/4 (Cody–Waite, three-part π/2), then fdlibm's minimax
    polynomials of sin r (degree 13) and cos r (degree 14) in z = r², each evaluated by
    Estrin's scheme (pairs in z, then z², z⁴: a shorter dependency chain than Horner's),
    and the quadrant k mod 4 (from floor(k/2) and floor(k/4)).
    """
    k = np.floor(x * TWO_OVER_PI + 0.5)
    r = ((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_3
    z = r * r
    z2 = z * z
    z4 = z2 * z2
    ps = (S1 + z * S2) + z2 * (S3 + z * S4) + z4 * (S5 + z * S6)
    pc = (C1 + z * C2) + z2 * (C3 + z * C4) + z4 * (C5 + z * C6)
    s = r + (r * z) * ps
    c = 1.0 - (0.5 * z - z2 * pc)
    # the quadrant k mod 4 in floating point (exact for |k| < 2⁵²): an integer conversion
    # has no AVX2 instruction and would leave the vector registers lane by lane
    half = np.floor(k * 0.5)
    if k - 2.0 * half != 0.0:  # k odd
        s, c = c, -s
    if half - 2.0 * np.floor(k * 0.25) != 0.0:  # k mod 4 ≥ 2
        s, c = -s, -c
    return s, c


def _jit_inline(fn):
    """``fn`` compiled to be inlined into the lane loop (with its flags, :data:`CONTRACT`),
    cached in the checked cache."""
    return jit(fn, inline="always", fastmath=set(CONTRACT))


def lane_sincos(x: float) -> tuple[float, float]:
    """The compiled :func:`_lane_sincos` (scalar; also callable from Python)."""
    return _compiled()["sincos"](x)


def _compiled():
    return memo("roboctrl.simulation.lanes", lambda: {
        "sincos": _jit_inline(_lane_sincos), "accel": _jit_inline(accel),
        "good": _jit_inline(_lane_good),
        # called through a pointer, not inlined: compiled once for every law kind (and
        # only by a summarised run; a stored one passes the empty kernel)
        "reduce": jit(_lane_reduce, fastmath=set(CONTRACT)), "no_reduce": jit(_no_reduce)})


_STREAMING = platform.machine().lower() in ("x86_64", "amd64")
"""Whether the samples are written with streaming stores (x86-64: SSE2's non-temporal
stores and ``sfence``; elsewhere plain stores)."""


def _streaming():
    """``(store, fence)`` for the samples a stored run writes: ``store(a, i, j, k, v)`` is
    ``a[i, j, k] = v`` (non-negative indices, ``v`` cast to the array's type) as a
    non-temporal store (LLVM's ``!nontemporal``), which writes the
    line without reading it first (the write-allocate read of a cached store), and
    ``fence()`` (``sfence``) orders those stores before the thread's results are read. A
    block's samples are contiguous rows, so the stores fill whole lines. W3's 96 MB of
    samples on two threads: 47.9 → 43.0 ms (alternating runs), the same numbers."""
    def build():
        from llvmlite import ir
        from numba import types
        from numba.core import cgutils
        from numba.extending import intrinsic

        if not _STREAMING:  # plain stores, and nothing to order
            def plain_store(a, i, j, k, v):
                a[i, j, k] = v

            def no_fence():
                pass
            return _jit_inline(plain_store), _jit_inline(no_fence)

        @intrinsic
        def store(typingctx, a, i, j, k, v):
            def codegen(context, builder, signature, args):
                ty = signature.args[0]
                ary = context.make_array(ty)(context, builder, args[0])
                ptr = cgutils.get_item_pointer2(
                    context, builder, data=ary.data,
                    shape=cgutils.unpack_tuple(builder, ary.shape),
                    strides=cgutils.unpack_tuple(builder, ary.strides), layout=ty.layout,
                    inds=list(args[1:4]))
                value = context.cast(builder, args[4], signature.args[4], ty.dtype)
                st = builder.store(value, ptr)
                st.set_metadata("nontemporal",
                                builder.module.add_metadata([ir.Constant(ir.IntType(32), 1)]))
                return context.get_dummy_value()
            return types.void(a, i, j, k, v), codegen

        @intrinsic
        def fence(typingctx):
            def codegen(context, builder, signature, args):
                fn = cgutils.get_or_insert_function(
                    builder.module, ir.FunctionType(ir.VoidType(), []), "llvm.x86.sse.sfence")
                builder.call(fn, [])
                return context.get_dummy_value()
            return types.void(), codegen
        return store, fence
    return memo("roboctrl.simulation.lanes.streaming", build)


def accepts(mk: ModelKernel, lk: LawKernel, state_bound: float) -> bool:
    """Whether the lane loop runs this closed loop: a closed-form 2R plant, a law with a
    lane form (nominal model, if any, a 2R), an unbatched reference, and a state bound
    inside the range where :func:`lane_sincos` is exact."""
    lane = lk.lane
    if not (mk.lane and lane is not None and lane.kind in KINDS
            and state_bound <= LANE_ANGLE_MAX):
        return False
    if lane.kind in ("pd+g", "feedback_linearization", "paden_panja") and lane.nominal is None:
        return False
    ref = lane.reference
    return lane.kind in ("pd", "pd+g") or (ref is not None and ref.params.batch_shape == ()
                                           and ref.n == 2)


def lane_law(kind: str) -> Any:
    """``(u1, u2, dz1, dz2)`` of the joint-space law ``kind`` on the 2R, scalar (one
    member), as an inlined compiled function of the lane loop.

    The same laws as the kernels of :func:`roboctrl.control.regulation.pd_kernel`,
    :class:`~roboctrl.control.PID`, :class:`~roboctrl.control.FeedbackLinearization` and
    :class:`~roboctrl.control.PadenPanja`; lane ``j``'s gains and vectors are rows ``G_*``
    of the gain block ``GB``; ``n1 … n7`` = (a1 … a5, fv1, fv2) of the nominal model; the
    reference ``(r, ṙ, r̈)`` is shared.
    """
    PD, PDG, PID, FL = kind == "pd", kind == "pd+g", kind == "pid", \
        kind == "feedback_linearization"

    def law(GB, j, r1, r2, dr1, dr2, ddr1, ddr2, q1, q2, v1, v2, z1, z2,
            c1, c2, s2, c12, n1, n2, n3, n4, n5, n6, n7):
        k11, k12 = GB[0 * LANES + j], GB[1 * LANES + j]
        k21, k22 = GB[2 * LANES + j], GB[3 * LANES + j]
        d11, d12 = GB[4 * LANES + j], GB[5 * LANES + j]
        d21, d22 = GB[6 * LANES + j], GB[7 * LANES + j]
        dz1, dz2 = 0.0, 0.0
        if PD or PDG:
            e1, e2 = GB[G_V1 * LANES + j] - q1, GB[(G_V1 + 1) * LANES + j] - q2
            u1 = GB[G_V2 * LANES + j] + (k11 * e1 + k12 * e2) - (d11 * v1 + d12 * v2)
            u2 = GB[(G_V2 + 1) * LANES + j] + (k21 * e1 + k22 * e2) - (d21 * v1 + d22 * v2)
            if PDG:
                u1 += n4 * c1 + n5 * c12
                u2 += n5 * c12
            return u1, u2, dz1, dz2
        e1, e2 = r1 - q1, r2 - q2
        de1, de2 = dr1 - v1, dr2 - v2
        if PID:
            i11, i12 = GB[8 * LANES + j], GB[9 * LANES + j]
            i21, i22 = GB[10 * LANES + j], GB[11 * LANES + j]
            u1 = (k11 * e1 + k12 * e2) + (i11 * z1 + i12 * z2) + (d11 * de1 + d12 * de2)
            u2 = (k21 * e1 + k22 * e2) + (i21 * z1 + i22 * z2) + (d21 * de1 + d22 * de2)
            return u1, u2, e1, e2
        m11 = n1 + 2.0 * n2 * c2
        m12 = n3 + n2 * c2
        m22 = n3
        h = n2 * s2
        g1 = n4 * c1 + n5 * c12
        g2 = n5 * c12
        if FL:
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

    return _jit_inline(law)


def _lane_good(KW, XS, j, NX, sb, tb):
    """Whether lane ``j``'s sample is good: q, q̇ within ±sb (false for NaN), z and u finite,
    |u| ≤ tb (``&`` rather than ``and``: no branch per test, so a loop over the lanes
    vectorises)."""
    u1, u2 = KW[6 * LANES + j], KW[7 * LANES + j]
    good = (abs(u1) <= tb) & (abs(u2) <= tb) & (abs(u1) < math.inf) & (abs(u2) < math.inf)
    for i in range(NX):
        x = XS[i * LANES + j]
        good &= (abs(x) <= sb) if i < 4 else (abs(x) < math.inf)
    return good


def _lane_reduce(KW, XS, GB, RD, blk, L, r1, r2, wi, setpoint):
    """Fold the sample of lanes ``0 … L-1`` (members ``blk …``) into their reductions, the
    columns ``blk + j`` of ``RD`` (5, B), zero at the start (see the lane loop):
    :math:`\\max |u_1|`, :math:`\\max |u_2|`, :math:`\\max \\epsilon`, the trapezoid
    :math:`w_i(\\epsilon + \\epsilon_{prev})` added to the integral (``wi`` = h/2, 0 at the
    first sample) and :math:`\\epsilon_{prev} = \\epsilon`, with :math:`\\epsilon = \\|r -
    q\\|^2`, ``r`` the reference sample ``(r1, r2)`` or, with ``setpoint``, the lane's
    setpoint (row ``G_V1`` of ``GB``)."""
    for j in range(L):
        b = blk + j
        a = abs(KW[6 * LANES + j])
        m = RD[0, b]
        RD[0, b] = a if a > m else m
        a = abs(KW[7 * LANES + j])
        m = RD[1, b]
        RD[1, b] = a if a > m else m
        if setpoint:
            d1 = GB[G_V1 * LANES + j] - XS[j]
            d2 = GB[(G_V1 + 1) * LANES + j] - XS[LANES + j]
        else:
            d1 = r1 - XS[j]
            d2 = r2 - XS[LANES + j]
        e = d1 * d1 + d2 * d2
        m = RD[2, b]
        RD[2, b] = e if e > m else m
        RD[3, b] += wi * (e + RD[4, b])
        RD[4, b] = e


def _no_reduce(KW, XS, GB, RD, blk, L, r1, r2, wi, setpoint):
    """The ``reduce_`` of a lane loop that stores its samples: nothing."""


def _no_reference(t, P, out):
    for i in range(8):
        out[i] = 0.0


#: steps per window of reference samples (:func:`reference_window`)
WINDOW = 256
#: columns of a window row: (r, ṙ, r̈, r⃛) at t_k, at t_k + h/2 and at t_k + h
RW_COLS = 24


def reference_window(ref: Any) -> Any:
    """The compiled ``window(t, k0, count, h, hh, P, RW)`` of the reference kernel ``ref``
    (None: a reference of zeros): row ``i`` of ``RW`` (flat, :data:`RW_COLS` a row) holds
    what the kernel writes, :math:`(r, \\dot r, \\ddot r, \\dddot r)`, at the stage times of
    step ``k0 + i``: :math:`t_k`, :math:`t_k + h/2`, :math:`t_k + h` (the last step:
    :math:`t_k` alone). The lane loop calls it through a pointer, once per :data:`WINDOW`
    steps, so one lane loop serves every reference; the kernel's code is inlined into the
    window, compiled as it is on its own (no fast-math flags)."""
    key = kernel_key(reference_window, ref)
    return memo(key, lambda: _build_window(ref, key))


def _build_window(ref, key):
    # the kernel's own code inlined into the window (no call per evaluation)
    ev = jit(_copy(_no_reference if ref is None else ref.fn.py_func), cache=False,
             inline="always")

    def window(t, k0, count, h, hh, P, RW):
        steps = t.shape[0] - 1
        for i in range(count):
            k = k0 + i
            tk = t[k]
            o = i * RW_COLS
            ev(tk, P, RW[o:o + 8])
            if k < steps:
                ev(tk + hh, P, RW[o + 8:o + 16])
                ev(tk + h, P, RW[o + 16:o + 24])

    return cached_jit(window, key, signature=signatures()["reference_window"])


def lane_loop(kind: str, plant: ModelKernel) -> Any:
    """The compiled lane loop ``run(window, reduce_, b0, b1, t, …)`` of law ``kind`` on the
    2R ``plant`` (whose key names the source of :func:`accel`): one per law kind, whatever
    the reference, which it reads from windows of samples that ``window`` (a
    :func:`reference_window`, a function-typed argument) fills once per :data:`WINDOW`
    steps: one pointer call per window, and the reference's own evaluations at the stage
    times (the same numbers as evaluating it in the loop). ``reduce_`` (the pointer to
    :func:`_lane_reduce`, one kernel for every kind) folds a summarised run's samples:
    called, not compiled into each loop (inlined, it cost each loop ≈ 0.3 s of compilation)."""
    key = kernel_key(lane_loop, kind, plant)
    return memo(key, lambda: _build(kind, key))


def _build(kind, key):
    from numba import types as T

    fns = _compiled()
    sincos, accel_, lane_good = fns["sincos"], fns["accel"], fns["good"]
    store, fence = _streaming()
    law = lane_law(kind)
    NZ = 2 if kind == "pid" else 0
    NX = 4 + NZ
    SETPOINT = kind in ("pd", "pd+g")  # the error is the lane's setpoint minus q

    def run(window, reduce_, b0, b1, t, p, pn, rp, keep, RD, G, sb, tb, re, X, U, XF, UF,
            status, fail, XS, KK, GB, RW, XP):
        """Integrate the 2R members ``b0 … b1-1`` with RK4, LANES at a time.

        The same closed loop, checks, status codes and recorded samples (every ``re``-th
        and the last, slot ``⌈k / re⌉`` written at every step) as the member loop, with
        ``X`` (T, B, nx) and ``U`` (T, B, 2) time-major (a block writes contiguous rows)
        and the gains ``G`` (B, NG) a row per member. A stage
        of all lanes of a block is one loop of fixed length over the lanes that reads the
        state, the previous stage and the gains and writes only its own stage row, which
        LLVM vectorises; a block with fewer members fills its spare lanes with copies of
        its first member and discards them. A member that fails keeps being integrated
        with its block (its status and sample are those of the first failure); a block
        whose members have all failed stops.

        With ``keep`` 0 the loop stores no trajectory: slot 0 of ``X``, ``U`` (1, B, ·)
        gets each member's last sample (a failure's sample is in ``XF``, ``UF`` as always:
        the sample, or the state before a step that turned non-finite, kept in ``XP``), and
        the loop reduces every step's sample itself into the columns of ``RD`` (5, B), with
        :math:`\\epsilon_k = \\|r(t_k) - q_k\\|^2` against the stage-0 reference samples (the
        lane's setpoint under PD laws): :math:`\\max_k |u_{k,1}|`, :math:`\\max_k |u_{k,2}|`,
        :math:`\\max_k \\epsilon_k`, :math:`\\sum_k \\tfrac h2(\\epsilon_{k-1} + \\epsilon_k)`
        and the last :math:`\\epsilon_k` (the reductions of
        :class:`~roboctrl.simulation.result.Reduction`; a failed member's are left to the
        caller to blank).
        """
        steps = t.shape[0] - 1
        h = t[steps] / steps
        hh = 0.5 * h
        h6 = h / 6.0
        K = RW.shape[0] // RW_COLS
        a1, a2, a3, a4, a5, f1, f2 = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
        n1, n2, n3, n4, n5, n6, n7 = pn[0], pn[1], pn[2], pn[3], pn[4], pn[5], pn[6]
        for blk in range(b0, b1, LANES):
            L = min(LANES, b1 - blk)
            # the lanes computed: L rounded up to the vector width (a lone member costs
            # one vector iteration, not LANES)
            NL = min(LANES, (L + 3) // 4 * 4)
            for j in range(LANES):
                b = blk + (j if j < L else 0)
                if j < L:
                    status[b] = OK
                    fail[b] = -1
                for i in range(NX):
                    XS[i * LANES + j] = X[0, b, i]
                for st in range(4):
                    for i in range(8):
                        KK[st, i * LANES + j] = 0.0
                for r in range(NG):
                    GB[r * LANES + j] = G[b, r]
            alive = L
            s = 0  # the slot of this sample
            cr = 0  # k mod re
            # windows of K steps: the reference samples of the window, then its steps (the
            # call out of the steps' loop, so nothing there is opaque to the compiler)
            for k0 in range(0, steps + 1, K):
                window(t, k0, min(K, steps + 1 - k0), h, hh, rp, RW)
                for k in range(k0, min(k0 + K, steps + 1)):
                    w = k - k0
                    last = k == steps
                    sw = s
                    for st in range(1 if last else 4):
                        if st == 0:
                            c, sp, o = 0.0, 3, 0
                        elif st == 3:
                            c, sp, o = h, 2, 16
                        else:
                            c, sp, o = hh, st - 1, 8
                        o += w * RW_COLS
                        r1, r2, dr1, dr2 = RW[o], RW[o + 1], RW[o + 2], RW[o + 3]
                        ddr1, ddr2 = RW[o + 4], RW[o + 5]
                        KR = KK[sp]
                        KW = KK[st]
                        # the stage of every lane of the block: one vectorised loop
                        for j in range(NL):
                            q1 = XS[j] + c * KR[j]
                            q2 = XS[LANES + j] + c * KR[LANES + j]
                            v1 = XS[2 * LANES + j] + c * KR[2 * LANES + j]
                            v2 = XS[3 * LANES + j] + c * KR[3 * LANES + j]
                            z1, z2 = 0.0, 0.0
                            if NZ > 0:
                                z1 = XS[4 * LANES + j] + c * KR[4 * LANES + j]
                                z2 = XS[5 * LANES + j] + c * KR[5 * LANES + j]
                            s1, c1 = sincos(q1)
                            s2, c2 = sincos(q2)
                            c12 = c1 * c2 - s1 * s2
                            u1, u2, dz1, dz2 = law(GB, j, r1, r2, dr1, dr2, ddr1, ddr2, q1, q2,
                                                   v1, v2, z1, z2, c1, c2, s2, c12,
                                                   n1, n2, n3, n4, n5, n6, n7)
                            w1, w2 = accel_(
                                u1 + GB[G_DIST * LANES + j], u2 + GB[(G_DIST + 1) * LANES + j],
                                v1, v2, c1, c2, s2, c12, a1, a2, a3, a4, a5, f1, f2)
                            KW[j] = v1
                            KW[LANES + j] = v2
                            KW[2 * LANES + j] = w1
                            KW[3 * LANES + j] = w2
                            if NZ > 0:
                                KW[4 * LANES + j] = dz1
                                KW[5 * LANES + j] = dz2
                            KW[6 * LANES + j] = u1
                            KW[7 * LANES + j] = u2
                        if st == 0:
                            # the sample: u, and its check (q, q̇ within ±sb — false for NaN —,
                            # z and u finite, |u| ≤ tb), outside the vectorised loop (a branch
                            # there stops the vectoriser): the samples are stored, whether any
                            # lane is bad is one vectorised reduction, and only then are the
                            # lanes looked at one by one
                            for j in range(L if keep != 0 or last else 0):
                                store(U, s, blk + j, 0, KW[6 * LANES + j])
                                store(U, s, blk + j, 1, KW[7 * LANES + j])
                                for i in range(NX):
                                    store(X, s, blk + j, i, XS[i * LANES + j])
                            some_bad = False
                            for j in range(L):
                                some_bad |= not lane_good(KW, XS, j, NX, sb, tb)
                            for j in range(L if some_bad else 0):
                                u1, u2 = KW[6 * LANES + j], KW[7 * LANES + j]
                                good = lane_good(KW, XS, j, NX, sb, tb)
                                if not good and status[blk + j] == OK:
                                    status[blk + j] = BAD_SAMPLE
                                    fail[blk + j] = k
                                    alive -= 1
                                    for i in range(NX):
                                        XF[blk + j, i] = XS[i * LANES + j]
                                    UF[blk + j, 0] = u1
                                    UF[blk + j, 1] = u2
                            if keep == 0:  # the sample's reductions, every lane at once
                                reduce_(KW, XS, GB, RD, blk, L, r1, r2,
                                        hh if k > 0 else 0.0, SETPOINT)
                            elif cr == 0 or last:
                                s += 1
                    if last or alive == 0:
                        break
                    K0, K1, K2, K3 = KK[0], KK[1], KK[2], KK[3]
                    if keep == 0:  # the sample, for a step that turns non-finite
                        for o in range(NX * LANES):
                            XP[o] = XS[o]
                    finite = True  # every new state finite: the per-member check is skipped
                    for i in range(NX):
                        for j in range(NL):
                            o = i * LANES + j
                            x = XS[o] + h6 * (K0[o] + 2.0 * (K1[o] + K2[o]) + K3[o])
                            XS[o] = x
                            finite &= abs(x) < math.inf
                    for j in range(0 if finite else L):
                        good = True
                        for i in range(NX):
                            good = good and abs(XS[i * LANES + j]) < math.inf
                        if not good and status[blk + j] == OK:
                            status[blk + j] = NONFINITE_STEP
                            fail[blk + j] = k + 1
                            alive -= 1
                            for i in range(NX):  # the last finite sample
                                XF[blk + j, i] = X[sw, blk + j, i] if keep != 0 else \
                                    XP[i * LANES + j]
                            UF[blk + j, 0] = K0[6 * LANES + j]
                            UF[blk + j, 1] = K0[7 * LANES + j]
                    if alive == 0:
                        break
                    cr += 1
                    if cr == re:
                        cr = 0
                if alive == 0:
                    break
        fence()  # the samples' streaming stores, before the caller reads them

    s = signatures()
    a1, a2, a3, i1, f8, i8 = s["a1"], s["a2"], s["a3"], s["i1"], T.float64, T.int64
    sig = T.void(s["reference_window_fn"], s["lane_reduce_fn"], i8, i8, a1, a1, a1, a1, i8, a2,
                 a2, f8, f8, i8, a3, a3, a2, a2, i1, i1, a1, a2, a1, a1, a1)
    # the stage, the law, the dynamics and the sine/cosine inlined into it use FMAs
    return cached_jit(run, key, signature=sig, options={"fastmath": set(CONTRACT)})


def scratch() -> tuple[np.ndarray, ...]:
    """The work arrays of one thread of the lane loop, flat with the lane last (entry
    ``r·LANES + j`` of row ``r``, so the rows are a constant distance apart for LLVM): the
    state of the lanes of a block (6 rows), per RK4 stage its derivatives and u (4 × 8
    rows), the gains (NG rows); a window of reference samples (:func:`reference_window`);
    and the state before the step of a run that stores no samples (6 rows)."""
    return (np.zeros(6 * LANES), np.zeros((4, 8 * LANES)), np.zeros(NG * LANES),
            np.full(WINDOW * RW_COLS, np.nan), np.zeros(6 * LANES))


def run(mk: ModelKernel, lk: LawKernel, dist: ArrayLike | None, x0: np.ndarray, t_final: float,
        dt: float, sb: float, tb: float, *, record_every: int = 1,
        reduce: Reduction | None = None) -> dict[str, Any]:
    """Run the closed loop in the lane loop (see :func:`accepts`); the raw result dict of
    :func:`~roboctrl.simulation.loop.drive`, with the run's ``batch`` shape."""
    lane = lk.lane
    batch, _, t, _ = grid(x0, t_final, dt)
    nx = x0.shape[-1]
    gain_batch = np.broadcast_shapes(*(np.shape(a)[: np.ndim(a) - d] for a, d in (
        (lane.Kp, 2), (lane.Kd, 2), (lane.K3 if lane.K3 is not None else np.zeros((2, 2)), 2),
        (lane.v1 if lane.v1 is not None else np.zeros(2), 1),
        (lane.v2 if lane.v2 is not None else np.zeros(2), 1), (dist, 1))))
    batch = np.broadcast_shapes(batch, gain_batch)
    B = math.prod(batch)
    # the per-member gains and vectors as the rows of G (columns G_*)
    G = np.zeros((B, NG))
    for col, a, tail in ((G_KP, lane.Kp, (2, 2)), (G_KD, lane.Kd, (2, 2)),
                         (G_K3, lane.K3, (2, 2)), (G_V1, lane.v1, (2,)),
                         (G_V2, lane.v2, (2,)), (G_DIST, dist, (2,))):
        if a is None:
            continue
        if batch == ():  # one run: the row as it is (no broadcast, no copy)
            G[0, col: col + math.prod(tail)] = np.ravel(a)
        else:
            G[:, col: col + math.prod(tail)] = rows(a, batch, tail)
    pn = np.zeros(7)  # the nominal 2R's (a1 … a5, fv1, fv2); zeros for laws without
    if lane.nominal is not None:
        pn[:] = np.asarray(lane.nominal, float)[:7]
    ref = lane.reference
    rp = np.zeros(1) if ref is None else np.array(ref.params.rows(())[0], dtype=float)
    # a run reduced on the fly is reduced inside the loop (nothing stored, no chunks): its
    # error, if any, is a joint-space reference minus q, the reference the loop reads (or
    # under PD laws the setpoint)
    error = None if reduce is None else reduce.error
    inside = reduce is not None and (error is None or getattr(error, "reference", None)
                                     is not None)
    loop = functools.partial(lane_loop(lane.kind, mk),
                             pointer(reference_window(ref), "reference_window"),
                             pointer(_compiled()["reduce" if inside else "no_reduce"],
                                     "lane_reduce"))
    RD = np.zeros((5, B if inside else 1))  # (written by absolute member index: no chunks)
    out = drive(loop, t, (np.array(mk.p, dtype=float), pn, rp, 0 if inside else 1, RD),
                (G,), rows(x0, batch, (nx,)), 2, sb, tb, block=LANES, work=scratch,
                member_major=False, record_every=record_every,
                reduce=None if inside else reduce, last_only=inside)
    if inside:
        reduce.take(out.pop("x")[0], out.pop("u")[0], RD.T, out["fail"])
    out["batch"] = batch
    return out
