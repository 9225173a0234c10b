"""The digital controller and the imperfect robot: sampling, actuators, sensors, joint stops.

Three parts a user hands to :func:`roboctrl.simulate` (``actuator=``, ``sensor=``,
``joint_limits=``), each with its numpy form (the reference) and, beside it, its compiled
form, which the sampled member loop of :mod:`roboctrl.simulation.loop` calls:

**Sampled-data control** (``control_period=T_c``, a multiple :math:`m` of ``dt``). The law
is evaluated at the sample instants :math:`t_k = k T_c` only, on the measured
:math:`\\hat q_k, \\hat{\\dot q}_k`, and its command is held (zero-order hold) until the
next sample; the plant is integrated with RK4 at ``dt`` in between. The law's state is
held as well and advanced at the samples by forward Euler,
:math:`z_{k+1} = z_k + T_c\\,\\dot z(t_k, \\hat q_k, \\hat{\\dot q}_k, z_k)` (so
:math:`z(t) = z_k` on :math:`[t_k, t_{k+1})`). A computation delay of ``control_delay``
:math:`= d` samples applies the command :math:`u_k` during :math:`[t_{k+d}, t_{k+d+1})`;
before the first command arrives the actuator outputs zero. With an ``actuator`` or a
``sensor`` but no ``control_period``, the law is sampled at every step
(:math:`T_c = dt`, a digital controller at the integration rate), not at every RK4 stage.

:class:`Actuator` — the applied torque is the command clipped to :math:`\\pm\\tau_{max}`,
then, with a rate limit :math:`r`, to :math:`\\tau_{k-1} \\pm r T_c` (from
:math:`\\tau_{-1} = 0`): :math:`\\tau_k = \\mathrm{clip}(\\mathrm{clip}(u_k, \\pm\\tau_{max}),
\\tau_{k-1} \\pm rT_c)`. ``result.saturated_time`` is the time, per member and joint,
during which the applied torque was at :math:`\\pm\\tau_{max}` or differed from the command
(so a law that saturates itself at the actuator's limit counts as saturated too).

:class:`Sensor` — encoder quantisation and noise,
:math:`\\hat q_k = \\rho\\,\\lfloor (q(t_k) + \\nu_k)/\\rho + \\tfrac12\\rfloor` with the
resolution :math:`\\rho` (``2π / counts_per_rev``) and
:math:`\\nu_k \\sim \\mathcal N(0, \\sigma^2)` drawn once per run from
:class:`numpy.random.Generator` streams (``SeedSequence(seed).spawn(B)``: member ``b`` of
a batch gets child ``b``, independent of the others; a single run is member 0), so both
paths consume the same numbers. The velocity the law sees (``velocity=``): ``"exact"``
:math:`\\dot q(t_k)`; ``"difference"`` :math:`(\\hat q_k - \\hat q_{k-1})/T_c`;
``"filtered"`` the first-order filtered derivative :math:`\\omega_c s/(s + \\omega_c)`,
:math:`\\omega_c = 2\\pi f_c`, discretised by Tustin's rule:

.. math:: v_k = \\frac{2 - \\omega_c T_c}{2 + \\omega_c T_c}\\, v_{k-1}
    + \\frac{2\\omega_c}{2 + \\omega_c T_c}\\,(\\hat q_k - \\hat q_{k-1}),

with :math:`\\hat q_{-1} = \\hat q_0`, :math:`v_{-1} = 0` (the estimator starts at rest);
the cut-off must lie below the Nyquist frequency :math:`1/(2T_c)`.

:class:`JointLimits` — stiff unilateral stops added to the plant at every stage:
:math:`\\tau_{lim} = \\max(0, k(l - q) - d\\dot q)` below the lower stop,
:math:`-\\max(0, k(q - u) + d\\dot q)` above the upper one (a stop pushes, never pulls),
reported in ``result.limit_torque``. RK4 needs :math:`dt\\sqrt{k/M_{ii}} \\lesssim 2.8`.

With the rest of :func:`roboctrl.simulate`: the stored ``tau`` is the applied torque
(``tau_commanded`` the command before the actuator), ``torque_bound`` (which aborts a run)
is checked on the applied torque, a ``disturbance`` and an ``environment`` act on the plant
at every stage of the integrator; with ``method="adaptive"`` (numpy path) the plant is
integrated by Dormand–Prince restarted at every sample instant, so that no step crosses a
jump of the held torque. On the compiled path the parts run in the sampled member loop
(:func:`roboctrl.simulation.loop.sampled_loop`), never in the 2R lane loop
(``result.backend_reason`` says so); a run with joint stops only keeps the continuous
member loop, with the stops in the plant's kernel (:func:`limits_kernel`).

References: Franklin, Powell & Workman, *Digital Control of Dynamic Systems*, 3rd ed.,
§4.3 (ZOH equivalents), §6.3 (Tustin's rule); Åström & Wittenmark, *Computer-Controlled
Systems*, §7.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, check_finite, describe
from ..errors import DimensionError, ParameterError

__all__ = ["Actuator", "Sensor", "JointLimits", "VELOCITY_MODES", "Hardware", "resolve",
           "SamplerKernel", "sampler_kernel", "limits_kernel"]

#: the velocity estimates a :class:`Sensor` offers the law
VELOCITY_MODES = ("exact", "difference", "filtered")


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


def _positive(name, x, *, strict=True, batch=False):
    """A positive (``strict``) or non-negative finite float array: a scalar or a vector
    (``batch``: with leading axes), shape checked against the robot later."""
    a = check_finite(name, as_array(name, x))
    if a.ndim > 1 and not batch:
        raise DimensionError(f"{name}: expected a scalar or a vector (n,), got shape {a.shape}")
    if np.any(a <= 0 if strict else a < 0):
        raise ParameterError(f"{name}: expected {'positive' if strict else 'non-negative'} "
                             f"values, got {describe(x)}")
    return a


def _per_joint(name, a, n, *, batch=False):
    """``a`` (a scalar or ``(…, n)``; with ``batch`` also ``(…, 1)``, one value for every
    joint) as ``(…, n)``; DimensionError naming ``name``."""
    if a.ndim == 0:
        return np.full(n, float(a))
    if batch and a.ndim > 1 and a.shape[-1] == 1:
        return np.broadcast_to(a, a.shape[:-1] + (n,))
    if a.shape[-1] != n or (a.ndim > 1 and not batch):
        want = f"(..., {n})" if batch else f"({n},)"
        raise DimensionError(f"{name}: expected a scalar or shape {want} for the robot's "
                             f"{n} joints, got shape {a.shape}")
    return a


@dataclass(frozen=True, eq=False)
class Actuator:
    """Per-joint torque saturation that clips the command, and an optional rate limit.

    Parameters
    ----------
    torque_limit : float or array (…, n), optional
        :math:`\\tau_{max} > 0` [N·m or N]; ``None``: no limit. Leading axes are a batch
        (broadcast with the run's), e.g. a torque limit as a sweep axis (``(B, 1)``: one
        limit for every joint of a member).
    rate_limit : float or array (…, n), optional
        :math:`r > 0` [N·m/s]: the applied torque changes by at most :math:`r T_c` per
        sample; ``None``: no limit.

    The applied torque is
    :math:`\\tau_k = \\mathrm{clip}(\\mathrm{clip}(u_k, -\\tau_{max}, \\tau_{max}),
    \\tau_{k-1} - rT_c, \\tau_{k-1} + rT_c)`, :math:`\\tau_{-1} = 0`.

    >>> Actuator(torque_limit=20.0).apply(np.array([30.0, -5.0]), np.zeros(2), 1e-3, 2)
    array([20., -5.])
    """

    torque_limit: Any = None
    rate_limit: Any = None

    def __post_init__(self) -> None:
        for name in ("torque_limit", "rate_limit"):
            v = getattr(self, name)
            if v is not None:
                _set(self, name, _positive(f"actuator.{name}", v, batch=True))

    def limits(self, n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(τ_max, r)`` as arrays ``(…, n)`` (``inf`` where there is no limit)."""
        out = []
        for name in ("torque_limit", "rate_limit"):
            v = getattr(self, name)
            out.append(np.full(n, np.inf) if v is None
                       else _per_joint(f"actuator.{name}", v, n, batch=True))
        return out[0], out[1]

    def apply(self, command: ArrayLike, previous: ArrayLike, period: float,
              n: int) -> NDArray[np.float64]:
        """The applied torque :math:`\\tau_k` for the command ``u_k`` and the previous
        applied torque ``τ_{k-1}`` (numpy form; the compiled form is :func:`_actuate`)."""
        lim, rate = self.limits(n)
        tau = np.minimum(np.maximum(np.asarray(command, float), -lim), lim)
        step = rate * period
        prev = np.asarray(previous, float)
        return np.minimum(np.maximum(tau, prev - step), prev + step)

    def __repr__(self) -> str:
        def show(v):
            return None if v is None else v.tolist()
        return f"Actuator(torque_limit={show(self.torque_limit)}, rate_limit={show(self.rate_limit)})"


@dataclass(frozen=True, eq=False)
class Sensor:
    """Encoders (quantisation, Gaussian noise) and the velocity estimate the law sees.

    Parameters
    ----------
    resolution : float or array (n,), optional
        The encoder's step :math:`\\rho > 0` [rad or m]; ``None``: no quantisation.
    counts_per_rev : int or array (n,), optional
        Instead of ``resolution``: :math:`\\rho = 2\\pi / \\text{counts}` (revolute joints).
    noise_std : float or array (n,)
        :math:`\\sigma \\ge 0` of the additive Gaussian noise on :math:`q` [rad or m].
    seed : int, optional
        Seed of the noise (``numpy.random.SeedSequence``); ``None`` draws one when the
        sensor is made and keeps it in ``seed``, so a run can be repeated.
    velocity : {"exact", "difference", "filtered"}
    cutoff : float, optional
        :math:`f_c` [Hz] of ``"filtered"`` (required there), below :math:`1/(2T_c)`.

    The measurement and the estimates are stated in the module notes
    (:mod:`roboctrl.simulation.hardware`).

    >>> Sensor(counts_per_rev=4096).step(1)
    array([0.00153398])
    """

    resolution: Any = None
    counts_per_rev: Any = None
    noise_std: Any = 0.0
    seed: Any = None
    velocity: str = "exact"
    cutoff: Any = None

    def __post_init__(self) -> None:
        if self.resolution is not None and self.counts_per_rev is not None:
            raise ParameterError("sensor: expected resolution or counts_per_rev, not both")
        if self.resolution is not None:
            _set(self, "resolution", _positive("sensor.resolution", self.resolution))
        if self.counts_per_rev is not None:
            c = _positive("sensor.counts_per_rev", self.counts_per_rev)
            if np.any(c != np.round(c)):
                raise ParameterError(f"sensor.counts_per_rev: expected whole counts, got "
                                     f"{describe(self.counts_per_rev)}")
            _set(self, "counts_per_rev", c)
        _set(self, "noise_std", _positive("sensor.noise_std", self.noise_std, strict=False))
        if not isinstance(self.velocity, str) or self.velocity not in VELOCITY_MODES:
            raise ParameterError(f"sensor.velocity: expected one of {VELOCITY_MODES}, got "
                                 f"{describe(self.velocity)}")
        if self.velocity == "filtered":
            if self.cutoff is None:
                raise ParameterError("sensor.cutoff: expected the cut-off frequency [Hz] of "
                                     "velocity='filtered', got None")
            c = _positive("sensor.cutoff", self.cutoff)
            if c.ndim:
                raise DimensionError(f"sensor.cutoff: expected a scalar [Hz], got shape "
                                     f"{c.shape}")
            _set(self, "cutoff", float(c))
        elif self.cutoff is not None:
            raise ParameterError(f"sensor.cutoff: applies to velocity='filtered' only, got "
                                 f"cutoff={describe(self.cutoff)} with velocity="
                                 f"{self.velocity!r}")
        seed = self.seed
        if seed is None:
            seed = int(np.random.SeedSequence().entropy)
        elif isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ParameterError(f"sensor.seed: expected a non-negative integer or None, got "
                                 f"{describe(seed)}")
        _set(self, "seed", int(seed))

    def step(self, n: int) -> NDArray[np.float64]:
        """The quantisation step :math:`\\rho` per joint, shape (n,) (0: none)."""
        if self.resolution is not None:
            return _per_joint("sensor.resolution", self.resolution, n).astype(float)
        if self.counts_per_rev is not None:
            return 2.0 * math.pi / _per_joint("sensor.counts_per_rev", self.counts_per_rev, n)
        return np.zeros(n)

    def sigma(self, n: int) -> NDArray[np.float64]:
        """:math:`\\sigma` per joint, shape (n,)."""
        return _per_joint("sensor.noise_std", self.noise_std, n).astype(float)

    def noise(self, members: int, samples: int, n: int) -> NDArray[np.float64]:
        """The noise :math:`\\nu` of a run, shape ``(members, samples, n)``: member ``b``
        draws ``standard_normal((samples, n))`` from child ``b`` of
        ``SeedSequence(seed)``, scaled by :math:`\\sigma`."""
        sigma = self.sigma(n)
        out = np.empty((members, samples, n))
        for b, child in enumerate(np.random.SeedSequence(self.seed).spawn(members)):
            out[b] = np.random.Generator(np.random.PCG64(child)).standard_normal((samples, n))
        out *= sigma
        return out

    def quantise(self, q: ArrayLike, n: int) -> NDArray[np.float64]:
        """:math:`\\rho\\lfloor q/\\rho + \\frac12\\rfloor` (``q`` itself without a
        resolution); numpy form of the compiled :func:`_measure`."""
        rho = self.step(n)
        q = np.asarray(q, float)
        if not np.any(rho):
            return q
        safe = np.where(rho > 0, rho, 1.0)
        return np.where(rho > 0, safe * np.floor(q / safe + 0.5), q)

    def __repr__(self) -> str:
        res = None if self.resolution is None else self.resolution.tolist()
        cpr = None if self.counts_per_rev is None else self.counts_per_rev.tolist()
        return (f"Sensor(resolution={res}, counts_per_rev={cpr}, noise_std="
                f"{self.noise_std.tolist()}, seed={self.seed}, velocity={self.velocity!r}, "
                f"cutoff={self.cutoff})")


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Stiff unilateral joint stops at ``lower`` and ``upper``, part of the plant.

    Parameters
    ----------
    lower, upper : float or array (n,)
        The stops [rad or m], ``lower < upper``; ``-inf`` / ``inf`` for none on a joint.
    stiffness : float or array (n,)
        :math:`k > 0` [N·m/rad].
    damping : float or array (n,)
        :math:`d \\ge 0` [N·m·s/rad].

    .. math:: \\tau_{lim,i} = \\begin{cases} \\max(0,\\ k_i(l_i - q_i) - d_i\\dot q_i) & q_i < l_i\\\\
        -\\max(0,\\ k_i(q_i - u_i) + d_i\\dot q_i) & q_i > u_i\\\\ 0 & \\text{else.}\\end{cases}

    >>> JointLimits(-1.0, 1.0, stiffness=1e4, damping=0.0).torque([1.01], [0.0], 1)
    array([-100.])
    """

    lower: Any = -np.inf
    upper: Any = np.inf
    stiffness: Any = 1e4
    damping: Any = 1e2

    def __post_init__(self) -> None:
        for name in ("lower", "upper"):
            a = as_array(f"joint_limits.{name}", getattr(self, name))
            if np.any(np.isnan(a)) or a.ndim > 1:
                raise ParameterError(f"joint_limits.{name}: expected a number or a vector (n,) "
                                     f"(±inf for no stop), got {describe(a)}")
            _set(self, name, a)
        try:
            lo, up = np.broadcast_arrays(self.lower, self.upper)
        except ValueError:
            raise DimensionError(f"joint_limits.upper: expected the shape of lower "
                                 f"{self.lower.shape}, got {self.upper.shape}") from None
        if np.any(lo >= up):
            raise ParameterError(f"joint_limits.lower: expected below upper, got lower = "
                                 f"{describe(self.lower)}, upper = {describe(self.upper)}")
        _set(self, "stiffness", _positive("joint_limits.stiffness", self.stiffness))
        _set(self, "damping", _positive("joint_limits.damping", self.damping, strict=False))

    def arrays(self, n: int) -> tuple[NDArray[np.float64], ...]:
        """``(lower, upper, k, d)``, each of shape (n,)."""
        return tuple(_per_joint(f"joint_limits.{name}", getattr(self, name), n).astype(float)
                     for name in ("lower", "upper", "stiffness", "damping"))

    def torque(self, q: ArrayLike, dq: ArrayLike, n: int) -> NDArray[np.float64]:
        """:math:`\\tau_{lim}(q, \\dot q)` (…, n) (numpy form of :func:`_stop_torque`)."""
        lo, up, k, d = self.arrays(n)
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        below, above = q < lo, q > up
        out = np.zeros(np.broadcast_shapes(q.shape, dq.shape))
        with np.errstate(invalid="ignore"):  # a stop at ±inf: k·inf where it is not used
            if below.any():
                out = np.where(below, np.maximum(0.0, k * (lo - q) - d * dq), 0.0)
            if above.any():
                out = out - np.where(above, np.maximum(0.0, k * (q - up) + d * dq), 0.0)
        return out

    def __repr__(self) -> str:
        return (f"JointLimits(lower={self.lower.tolist()}, upper={self.upper.tolist()}, "
                f"stiffness={self.stiffness.tolist()}, damping={self.damping.tolist()})")


# -- the run's hardware, resolved for a robot of n joints ------------------------------------
@dataclass(frozen=True, eq=False)
class Hardware:
    """What :func:`resolve` resolved for one run: the sample period as ``m`` integration
    steps, the delay, and the parts as per-joint arrays. ``sampled`` is False for a run
    with joint limits only (the law stays continuous)."""

    n: int
    sampled: bool
    m: int = 1
    delay: int = 0
    actuator: Actuator | None = None
    sensor: Sensor | None = None
    joint_limits: JointLimits | None = None
    torque_limit: NDArray[np.float64] | None = None
    rate_limit: NDArray[np.float64] | None = None
    resolution: NDArray[np.float64] | None = None

    @property
    def velocity(self) -> str:
        return "exact" if self.sensor is None else self.sensor.velocity

    @property
    def noisy(self) -> bool:
        return self.sensor is not None and bool(np.any(self.sensor.sigma(self.n) > 0))

    def batch_shape(self) -> tuple[int, ...]:
        """The batch axes of the actuator's limits."""
        if self.torque_limit is None:
            return ()
        return np.broadcast_shapes(self.torque_limit.shape[:-1], self.rate_limit.shape[:-1])

    def samples(self, steps: int) -> int:
        """The sample instants of a run of ``steps`` steps: ``k = 0, m, 2m, … ≤ steps``."""
        return steps // self.m + 1

    def filter_coefficients(self, period: float) -> tuple[float, float]:
        """``(a, b)`` of the velocity estimate :math:`v_k = a v_{k-1} + b(\\hat q_k -
        \\hat q_{k-1})`: Tustin's rule for ``"filtered"``, ``(0, 1/T_c)`` for
        ``"difference"``."""
        if self.velocity == "filtered":
            w = 2.0 * math.pi * self.sensor.cutoff
            return (2.0 - w * period) / (2.0 + w * period), 2.0 * w / (2.0 + w * period)
        return 0.0, 1.0 / period

    def noise(self, members: int, steps: int) -> NDArray[np.float64]:
        """The noise of every member at every sample, (members, samples, n) (zeros)."""
        if not self.noisy:
            return np.zeros((members, self.samples(steps), self.n))
        return self.sensor.noise(members, self.samples(steps), self.n)


def _multiple(name, period, dt):
    ratio = period / dt
    m = round(ratio)
    if m < 1 or abs(ratio - m) > 1e-9 * max(1.0, ratio):
        raise ParameterError(f"{name}: expected a positive integer multiple of dt = {dt:g} s, "
                             f"got {period:g} s ({ratio:.6g} dt)")
    return int(m)


def resolve(n: int, dt: float, *, control_period: Any = None, control_delay: Any = 0,
             actuator: Actuator | None = None, sensor: Sensor | None = None,
             joint_limits: JointLimits | None = None) -> Hardware | None:
    """Check the hardware arguments of :func:`roboctrl.simulate` for a robot of ``n``
    joints and step ``dt``; ``None`` when none is given (the ideal loop of today).

    Each bad value is a ParameterError / DimensionError naming its argument."""
    for name, part, cls in (("actuator", actuator, Actuator), ("sensor", sensor, Sensor),
                            ("joint_limits", joint_limits, JointLimits)):
        if part is not None and not isinstance(part, cls):
            raise ParameterError(f"{name}: expected a roboctrl.simulation.{cls.__name__} or "
                                 f"None, got {type(part).__name__}")
    if isinstance(control_delay, bool) or not isinstance(control_delay, int | np.integer) \
            or control_delay < 0:
        raise ParameterError(f"control_delay: expected a non-negative integer (samples), got "
                             f"{describe(control_delay)}")
    if control_period is None and actuator is None and sensor is None:
        if control_delay:
            raise ParameterError("control_delay: needs a sampled controller (control_period, "
                                 "an actuator or a sensor)")
        if joint_limits is None:
            return None
        joint_limits.arrays(n)
        return Hardware(n, False, joint_limits=joint_limits)
    if control_period is None:
        m = 1
    else:
        a = check_finite("control_period", as_array("control_period", control_period))
        if a.shape != () or not a > 0:
            raise ParameterError(f"control_period: expected a positive scalar [s], got "
                                 f"{describe(control_period)}")
        m = _multiple("control_period", float(a), dt)
    lim = rate = res = None
    if actuator is not None:
        lim, rate = actuator.limits(n)
    if sensor is not None:
        res = sensor.step(n)
        sensor.sigma(n)
        if sensor.velocity == "filtered" and sensor.cutoff >= 0.5 / (m * dt):
            raise ParameterError(f"sensor.cutoff: expected below the Nyquist frequency "
                                 f"1/(2 T_c) = {0.5 / (m * dt):g} Hz, got {sensor.cutoff:g} Hz")
    if joint_limits is not None:
        joint_limits.arrays(n)
    return Hardware(n, True, m, int(control_delay), actuator, sensor, joint_limits,
                    lim, rate, res)


# -- the compiled forms ---------------------------------------------------------------------
@dataclass(frozen=True)
class SamplerKernel:
    """The compiled sensor and actuator of a run (:func:`sampler_kernel`), called by the
    sampled member loop (:func:`roboctrl.simulation.loop.sampled_loop`) at each sample
    ``s``::

        measure(s, q, dq, H, nu, C, st, qm, dqm)     actuate(s, u, H, st, cmd, tau, sat)

    ``H`` is the member's row of :meth:`rows` (ρ, τ_max, r T_c per joint), ``nu`` its noise
    (samples × n, flat), ``C`` = (a, b) of the velocity estimate, ``st`` the member's
    state (``state`` floats, zero at its start: the last q̂, the estimate, the delay line,
    the last applied torque). ``measure`` writes q̂ and its velocity estimate; ``actuate``
    the delayed command ``cmd``, the applied torque ``tau`` and ``sat`` (1.0 where they
    differ). The same arithmetic, in the same order, as the numpy form of
    :func:`roboctrl.simulation.core._run_sampled`.
    """

    n: int
    key: str
    measure: Any
    actuate: Any
    state: int
    coefficients: NDArray[np.float64]

    def rows(self, hw: Hardware, batch: tuple[int, ...]) -> NDArray[np.float64]:
        """The per-member rows ``H`` (prod(batch), 3n)."""
        n = hw.n
        rho = np.zeros(n) if hw.resolution is None else hw.resolution
        lim = np.full(n, np.inf) if hw.torque_limit is None else hw.torque_limit
        rate = np.full(n, np.inf) if hw.rate_limit is None else hw.rate_limit
        period = self.coefficients[2]
        parts = np.broadcast_arrays(np.broadcast_to(rho, batch + (n,)), lim, rate * period)
        return np.ascontiguousarray(np.concatenate(parts, axis=-1).reshape(-1, 3 * n))


def _flags(hw: Hardware) -> tuple[int, ...]:
    """The structure of a run's sampler: (n, velocity mode, quantised, noisy, delay,
    saturated, rate limited); one compiled sampler per structure."""
    act = hw.actuator is not None
    rate = act and bool(np.any(np.isfinite(hw.rate_limit)))
    quant = hw.resolution is not None and bool(np.any(hw.resolution))
    return (hw.n, VELOCITY_MODES.index(hw.velocity), int(quant), int(hw.noisy), hw.delay,
            int(act), int(rate))


def sampler_kernel(hw: Hardware, period: float) -> SamplerKernel:
    """The compiled :class:`SamplerKernel` of ``hw`` at the sample period ``period``."""
    from ..kernel import kernel_key, memo

    flags = _flags(hw)
    key = kernel_key(_sampler_factory, *flags)
    measure, actuate = memo(key, lambda: _sampler_factory(*flags))
    a, b = hw.filter_coefficients(period)
    n, d = hw.n, hw.delay
    return SamplerKernel(n, key, measure, actuate, (3 + d) * n, np.array([a, b, period]))


def _sampler_factory(N, VEL, QUANT, NOISE, D, ACT, RATE):
    """``(measure, actuate)`` of :class:`SamplerKernel` for one structure: the sensor's
    :math:`\\hat q = \\rho\\lfloor (q + \\nu)/\\rho + \\frac12\\rfloor`, its estimate
    :math:`v_k = a v_{k-1} + b(\\hat q_k - \\hat q_{k-1})`, the delay line of ``D``
    samples and the actuator's two clips (module notes)."""
    from ..kernel import jit

    A = (2 + D) * N  # the last applied torque in st

    def measure(s, q, dq, H, nu, C, st, qm, dqm):
        for i in range(N):
            v = q[i]
            if NOISE:
                v = v + nu[s * N + i]
            if QUANT:
                r = H[i]
                if r > 0.0:
                    v = r * math.floor(v / r + 0.5)
            qm[i] = v
            if VEL == 0:
                dqm[i] = dq[i]
            else:
                if s == 0:
                    st[i] = v
                est = C[0] * st[N + i] + C[1] * (v - st[i])
                st[N + i] = est
                st[i] = v
                dqm[i] = est

    def actuate(s, u, H, st, cmd, tau, sat):
        for i in range(N):
            c = u[i]
            if D > 0:
                slot = 2 * N + (s % D) * N + i
                c = st[slot]
                st[slot] = u[i]
            cmd[i] = c
            t = c
            if ACT:
                lim = H[N + i]
                t = min(max(t, -lim), lim)
                if RATE:
                    step = H[2 * N + i]
                    prev = st[A + i]
                    t = min(max(t, prev - step), prev + step)
                st[A + i] = t
            tau[i] = t
            # at the limit (also when a law saturating itself commands exactly it), or clipped
            sat[i] = 0.0 if t == c and not (ACT and abs(t) >= H[N + i]) else 1.0

    return jit(measure, cache=False, inline="always"), jit(actuate, cache=False, inline="always")


def limits_kernel(limits: JointLimits, model: Any) -> Any:
    """The robot's :class:`~roboctrl.kernel.ModelKernel` ``model`` with the stops of
    ``limits``: its forward dynamics adds :math:`\\tau_{lim}(q, \\dot q)` to the torque
    (the compiled form of :meth:`JointLimits.torque`); the parameter vector is the
    model's followed by (lower, upper, k, d)."""
    import dataclasses

    from ..kernel import kernel_key, memo

    NP = int(model.p.shape[0])
    key = kernel_key(_limits_plant_factory, model, NP)
    fd = memo(key, lambda: _limits_plant_factory(model, NP))
    p = np.concatenate([np.asarray(model.p, float), *limits.arrays(model.n)])
    return dataclasses.replace(model, p=p, key=key, forward_dynamics=fd,
                               work=model.work + model.n, reuses_dynamics=False, lane=False)


def _limits_plant_factory(model, NP):
    """``forward_dynamics(q, dq, tau, p, ddq, w, share)`` of the model with joint stops
    (:meth:`JointLimits.torque`, the same branches)."""
    from ..kernel import jit

    n, fd, W = model.n, model.forward_dynamics, model.work

    def forward_dynamics(q, dq, tau, p, ddq, w, share):
        tc = w[W:W + n]
        for i in range(n):
            lo, up = p[NP + i], p[NP + n + i]
            k, d = p[NP + 2 * n + i], p[NP + 3 * n + i]
            f = 0.0
            if q[i] < lo:
                f = max(0.0, k * (lo - q[i]) - d * dq[i])
            elif q[i] > up:
                f = -max(0.0, k * (q[i] - up) + d * dq[i])
            tc[i] = tau[i] + f
        fd(q, dq, tc, p[:NP], ddq, w, False)

    return jit(forward_dynamics, cache=False)
