"""The measurement side of an identification experiment.

What a real arm gives: encoder positions (quantised, noisy) and motor torques (noisy) at a
sample period :math:`T_s`; no velocity, no acceleration. The usual processing (Swevers et
al. 1997, §IV; Gautier 1997) is a zero-phase low-pass filter and central differences:

.. math::

    \\hat q = \\rho\\,\\lfloor (q + \\nu)/\\rho + \\tfrac12\\rfloor,\\quad
    q_f = \\mathrm{filtfilt}(B, \\hat q),\\quad
    \\dot q_f = D q_f,\\quad \\ddot q_f = D \\dot q_f,\\quad \\tau_f = \\mathrm{filtfilt}(B, \\hat\\tau)

with :math:`B` a Butterworth low-pass of order ``order`` and cut-off :math:`f_c`
(``scipy.signal.butter``), applied forwards and backwards (``scipy.signal.filtfilt``: no
phase lag, magnitude :math:`|B|^2`), :math:`D` the central difference
(``numpy.gradient``) and :math:`\\rho = 2\\pi/\\text{counts}`. The torque passes the same
filter as the positions ("parallel filtering"), so both sides of :math:`\\tau = Y\\beta` see
the same distortion; a few filter lengths at both ends are dropped (``edge``). The filtered
noise is correlated over about :math:`1/(2f_c)`, so the samples are then decimated
(``decimate``, default :math:`\\lfloor f_s/(1.5 f_c)\\rfloor`: "parallel decimation",
Gautier 1997): the kept samples are nearly independent and :math:`\\sigma^2(W^TW)^{-1}` does not
understate the spread by the square root of the correlation length. A sampled controller
holds :math:`\\tau_k` over :math:`[t_k, t_{k+1})`; the central difference at :math:`t_k`
averages the accelerations on both sides, so the torque paired with it is
:math:`(\\tau_{k-1} + \\tau_k)/2`.

With :mod:`roboctrl.simulation.hardware` the encoder model is the simulator's own
``Sensor`` (the controller then runs on the measured positions), see :func:`run_experiment`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, check_finite
from ..errors import DimensionError, ParameterError

__all__ = ["Sensing", "Measurements", "measure", "ideal_measurements", "run_experiment"]


@dataclass(frozen=True)
class Sensing:
    """Encoder, torque sensor and filter settings.

    Parameters
    ----------
    counts_per_rev : int or None
        Encoder counts per revolution (``None``: no quantisation).
    q_noise : float
        Standard deviation of the position noise [rad].
    tau_noise : float or sequence
        Standard deviation of the torque noise, per joint or common [N m].
    cutoff : float
        Cut-off :math:`f_c` of the Butterworth filter [Hz].
    order : int
        Order of the Butterworth filter (run twice by ``filtfilt``).
    seed : int
        Seed of the noise (``numpy.random.default_rng``).
    decimate : int or None
        Keep every ``decimate``-th filtered sample (``None``:
        :math:`\\lfloor f_s/(1.5 f_c)\\rfloor`, so the kept samples' Nyquist frequency is
        :math:`0.75 f_c` and the filtered noise on them nearly uncorrelated).
    """

    counts_per_rev: int | None = None
    q_noise: float = 0.0
    tau_noise: float | tuple[float, ...] = 0.0
    cutoff: float = 10.0
    order: int = 4
    seed: int = 0
    decimate: int | None = None

    def __post_init__(self) -> None:
        if self.counts_per_rev is not None and (
                isinstance(self.counts_per_rev, bool) or int(self.counts_per_rev) != self.counts_per_rev
                or self.counts_per_rev < 1):
            raise ParameterError(f"sensing.counts_per_rev: expected a positive whole number, got "
                                 f"{self.counts_per_rev!r}")
        for name in ("q_noise", "cutoff"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v) or v < 0 or (
                    name == "cutoff" and v == 0):
                what = "positive" if name == "cutoff" else "non-negative"
                raise ParameterError(f"sensing.{name}: expected a {what} number, got {v!r}")
        tn = np.asarray(self.tau_noise, dtype=float)
        if tn.ndim > 1 or not np.all(np.isfinite(tn)) or np.any(tn < 0):
            raise ParameterError(f"sensing.tau_noise: expected a non-negative number or one per "
                                 f"joint, got {self.tau_noise!r}")
        if isinstance(self.order, bool) or not isinstance(self.order, int) or not 1 <= self.order <= 10:
            raise ParameterError(f"sensing.order: expected an integer in [1, 10], got {self.order!r}")
        if self.decimate is not None and (isinstance(self.decimate, bool) or not isinstance(
                self.decimate, int) or self.decimate < 1):
            raise ParameterError(f"sensing.decimate: expected an integer ≥ 1 or None, got "
                                 f"{self.decimate!r}")

    @property
    def resolution(self) -> float:
        """:math:`\\rho = 2\\pi/\\text{counts}` [rad] (0 without quantisation)."""
        return 0.0 if self.counts_per_rev is None else 2.0 * math.pi / self.counts_per_rev

    def tau_sigma(self, n: int) -> NDArray[np.float64]:
        """The torque noise per joint, shape (n,)."""
        s = np.asarray(self.tau_noise, dtype=float)
        if s.ndim == 1 and s.shape[0] != n:
            raise DimensionError(f"sensing.tau_noise: expected 1 or {n} values, got {s.shape[0]}")
        return np.broadcast_to(s, (n,)).copy()

    def quantise(self, q: ArrayLike) -> NDArray[np.float64]:
        """:math:`\\rho\\lfloor q/\\rho + \\tfrac12\\rfloor`."""
        q = np.asarray(q, dtype=float)
        rho = self.resolution
        return q if rho == 0 else rho * np.floor(q / rho + 0.5)


@dataclass(frozen=True)
class Measurements:
    """Processed samples: positions, velocities, accelerations and torques, each ``(N, n)``."""

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    ddq: NDArray[np.float64]
    tau: NDArray[np.float64]

    @property
    def n(self) -> int:
        return int(self.q.shape[1])

    def __len__(self) -> int:
        return int(self.t.shape[0])


def _samples(name: str, x: ArrayLike, shape=None) -> NDArray[np.float64]:
    a = check_finite(name, as_array(name, x))
    if a.ndim != 2 or (shape is not None and a.shape != shape):
        want = f"{shape}" if shape is not None else "(N, n)"
        raise DimensionError(f"{name}: expected samples of shape {want}, got {a.shape}")
    return a


def measure(t: ArrayLike, q_measured: ArrayLike, tau_measured: ArrayLike, sensing: Sensing,
            *, edge: int | None = None) -> Measurements:
    """Filter measured positions and torques and differentiate (module formula).

    ``q_measured`` and ``tau_measured`` are what the sensors gave (quantised, noisy), at
    the uniform times ``t``; ``edge`` samples are dropped at both ends (default: three
    periods of the cut-off, :math:`3/(f_c T_s)`), then every ``sensing.decimate``-th is kept.
    """
    from scipy.signal import butter, filtfilt

    t = check_finite("t", as_array("t", t))
    q = _samples("q_measured", q_measured)
    tau = _samples("tau_measured", tau_measured, q.shape)
    if t.ndim != 1 or t.shape[0] != q.shape[0]:
        raise DimensionError(f"t: expected shape ({q.shape[0]},), got {t.shape}")
    dt = float(t[1] - t[0])
    if not np.allclose(np.diff(t), dt, rtol=1e-6, atol=0):
        raise ParameterError("t: expected uniform sample times")
    nyq = 0.5 / dt
    if sensing.cutoff >= nyq:
        raise ParameterError(f"sensing.cutoff: expected below the Nyquist frequency {nyq:g} Hz, "
                             f"got {sensing.cutoff:g}")
    b, a = butter(sensing.order, sensing.cutoff / nyq)
    edge = int(math.ceil(3.0 / (sensing.cutoff * dt))) if edge is None else int(edge)
    if q.shape[0] <= 2 * edge + 3 * (sensing.order + 1):
        raise DimensionError(f"t: expected more than {2 * edge + 3 * (sensing.order + 1)} samples "
                             f"for this filter, got {q.shape[0]}")
    qf = filtfilt(b, a, q, axis=0)
    dq = np.gradient(qf, dt, axis=0)
    ddq = np.gradient(dq, dt, axis=0)
    tf = filtfilt(b, a, tau, axis=0)
    step = (max(1, int(1.0 / (1.5 * sensing.cutoff * dt))) if sensing.decimate is None
            else sensing.decimate)
    keep = slice(edge, q.shape[0] - edge, step)
    return Measurements(t=t[keep], q=qf[keep], dq=dq[keep], ddq=ddq[keep], tau=tf[keep])


def ideal_measurements(robot: Any, reference: Any, t: ArrayLike) -> Measurements:
    """Noise-free data of perfect tracking: :math:`q, \\dot q, \\ddot q` of the reference
    and :math:`\\tau = M\\ddot q + S\\dot q + g + F_v\\dot q` of the robot at each time."""
    t = check_finite("t", as_array("t", t))
    q, dq, ddq = reference.evaluate(t)
    tau = np.asarray(robot.inverse_dynamics(q, dq, ddq), dtype=float)
    return Measurements(t=t, q=q, dq=dq, ddq=ddq, tau=tau)


def _default_law(robot: Any, reference: Any) -> Any:
    """A PID tracking law (no model: the experiment's controller knows none), gains
    :math:`K_p = \\omega^2 m`, :math:`K_d = 2\\omega m`, :math:`K_i = \\omega^3 m/10` with
    :math:`\\omega = 15` rad/s and :math:`m` the diagonal of :math:`M(q)` at the start."""
    from ..control import PID

    q0 = reference.evaluate(0.0)[0]
    m = np.clip(np.diag(np.asarray(robot.inertia(q0), dtype=float)), 1e-3, None)
    w = 15.0
    return PID(np.diag(w * w * m), np.diag(0.1 * w**3 * m), np.diag(2.0 * w * m), reference)


def _hardware_sensor(sensing: Sensing, n: int):
    """The simulator's encoder model for ``sensing``, or None where the simulator has none."""
    try:
        from ..simulation.hardware import Sensor
    except ImportError:
        return None
    kw = {"noise_std": sensing.q_noise, "seed": sensing.seed}
    if sensing.counts_per_rev is not None:
        kw["counts_per_rev"] = sensing.counts_per_rev
    return Sensor(**kw)


def run_experiment(robot: Any, reference: Any, *, sensing: Sensing | None = None,
                   law: Any = None, dt: float = 1e-3, t_final: float | None = None,
                   backend: str = "auto") -> Measurements:
    """Simulate ``robot`` following ``reference`` under ``law`` (default: a PID tracking law)
    and return the processed measurements.

    Without ``sensing`` the true sampled state and torque are returned, with the exact
    acceleration :math:`\\ddot q = M^{-1}(\\tau - S\\dot q - g - F_v\\dot q)` of the robot
    (noise-free data). With ``sensing`` the positions are measured by the encoder model
    (the simulator's ``Sensor`` when it has one, the law then runs on the measurement),
    the applied torque gets Gaussian noise ``sensing.tau_noise``, and both pass
    :func:`measure`.
    """
    from ..simulation import simulate

    if sensing is not None and sensing.cutoff >= 0.5 / dt:
        raise ParameterError(f"sensing.cutoff: expected below the Nyquist frequency "
                             f"{0.5 / dt:g} Hz, got {sensing.cutoff:g}")
    law = _default_law(robot, reference) if law is None else law
    T = float(getattr(reference, "duration", t_final) if t_final is None else t_final)
    if not (T > 0 and math.isfinite(T)):
        raise ParameterError(f"t_final: expected a positive duration, got {T!r}")
    q0 = reference.evaluate(0.0)[0]
    sensor = None if sensing is None else _hardware_sensor(sensing, robot.n)
    kw = {} if sensor is None else {"sensor": sensor}
    res = simulate(robot, law, T, q0, dt=dt, backend=backend, **kw)
    if sensing is None:
        ddq = np.asarray(robot.forward_dynamics(res.q, res.dq, res.tau), dtype=float)
        return Measurements(t=res.t, q=res.q, dq=res.dq, ddq=ddq, tau=res.tau)
    rng = np.random.default_rng(sensing.seed)
    q_meas = getattr(res, "q_measured", None)
    if q_meas is None:
        q_meas = sensing.quantise(res.q + sensing.q_noise * rng.standard_normal(res.q.shape))
    tau = np.asarray(res.tau, dtype=float)
    if sensor is not None:  # a sampled controller: τ_k is held over [t_k, t_k+1)
        tau = np.concatenate([tau[:1], 0.5 * (tau[1:] + tau[:-1])])
    tau = tau + sensing.tau_sigma(robot.n) * rng.standard_normal(tau.shape)
    return measure(res.t, q_meas, tau, sensing)
