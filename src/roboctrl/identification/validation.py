"""Validation on held-out data, and the whole identification pipeline.

A model is validated by predicting the torque of a *second* experiment, along a motion
it was not identified on (Swevers et al. 1997, §V): :math:`\\hat\\tau = Y_B(q, \\dot q,
\\ddot q)\\hat\\beta` against the measured :math:`\\tau`, with the error per joint

.. math:: e_{rms,i} = \\Big(\\frac1N\\sum_k (\\tau_i(t_k) - \\hat\\tau_i(t_k))^2\\Big)^{1/2}.

:func:`identify` runs every step: the base set of the template's regressor, an optimised
excitation, the experiment (simulated on the true robot, sensors and filter), the
estimate, a held-out experiment along a random excitation, the prediction on it, and the
identified model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._figure import new_figure
from ..errors import DimensionError, ParameterError
from .base import BaseParameters, base_parameters, stack_regressor
from .estimation import Estimate, estimate
from .excitation import Excitation, Limits, optimise_excitation, random_excitation
from .measurement import Measurements, Sensing, run_experiment
from .model import IdentifiedModel, identified_planar2r

__all__ = ["Prediction", "Identification", "predict", "regressor_data", "identify",
           "identified_model"]


def regressor_data(template: Any, base: BaseParameters, data: Measurements
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(W, tau)``: the base regressor at every sample, ``(N, n, r)``, and the torques."""
    if data.n != template.n:
        raise DimensionError(f"data: expected {template.n} joints like the model, got {data.n}")
    W = base.regressor(stack_regressor(template, data.q, data.dq, data.ddq))
    return W, data.tau


@dataclass(frozen=True)
class Prediction:
    """Predicted against measured torque on held-out data.

    Attributes
    ----------
    t, tau, tau_hat : arrays
        Times ``(N,)``, measured and predicted torques ``(N, n)``.
    rms : numpy.ndarray (n,)
        :math:`e_{rms,i}` per joint [N m].
    """

    t: NDArray[np.float64]
    tau: NDArray[np.float64]
    tau_hat: NDArray[np.float64]
    rms: NDArray[np.float64]

    @property
    def relative_rms(self) -> NDArray[np.float64]:
        """:math:`e_{rms,i}` over the RMS of the measured torque of joint :math:`i`."""
        return self.rms / np.sqrt(np.mean(self.tau**2, axis=0))

    def plot(self, fig: Any = None, *, ax: Any = None) -> Any:
        """Measured and predicted torque per joint against time (one axis per joint; on
        the caller's ``fig`` or ``n`` Axes ``ax``, else a new pyplot-free figure)."""
        n = self.tau.shape[1]
        fig, grid = new_figure(n, 1, fig=fig, ax=ax, figsize=(7.0, 1.8 * n + 0.6),
                               **({} if ax is not None else {"sharex": True}))
        axes = grid[:, 0]
        for i, ax in enumerate(axes):
            ax.plot(self.t, self.tau[:, i], color="0.6", lw=1.0, label="measured")
            ax.plot(self.t, self.tau_hat[:, i], color="C0", lw=1.0, ls="--", label="predicted")
            ax.set_ylabel(f"τ{i + 1} [N m]")
            ax.text(0.99, 0.92, f"RMS {self.rms[i]:.3g}", transform=ax.transAxes, ha="right",
                    va="top", fontsize=8)
        axes[0].legend(loc="upper left", fontsize=8)
        axes[-1].set_xlabel("t [s]")
        if ax is None:
            fig.suptitle("held-out torque prediction")
        return fig


def predict(template: Any, base: BaseParameters, beta: NDArray[np.float64],
            data: Measurements) -> Prediction:
    """:math:`\\hat\\tau = Y_B\\hat\\beta` on ``data`` and its RMS error per joint."""
    W, tau = regressor_data(template, base, data)
    tau_hat = W @ np.asarray(beta, float)
    rms = np.sqrt(np.mean((tau - tau_hat) ** 2, axis=0))
    return Prediction(t=data.t, tau=tau, tau_hat=tau_hat, rms=rms)


@dataclass(frozen=True)
class Identification:
    """The outcome of :func:`identify`.

    Attributes
    ----------
    base : BaseParameters
    excitation : Excitation
    estimate : Estimate
    true_beta : numpy.ndarray or None
        :math:`T a` of the simulated robot (when its parameters fit the template's).
    prediction : Prediction
        On the held-out experiment.
    model : RobotModel
        The identified model (a law takes it as its nominal model).
    """

    base: BaseParameters
    excitation: Excitation
    estimate: Estimate
    true_beta: NDArray[np.float64] | None
    prediction: Prediction
    model: Any

    def summary(self) -> dict[str, Any]:
        """Plain numbers for reports and the command line."""
        out = {"rank": self.base.rank, "parameters": self.base.size,
               "condition_initial": self.excitation.initial_condition,
               "condition": self.excitation.condition,
               "limit_ratio": self.excitation.limit_ratio,
               "method": self.estimate.method,
               "rms": self.prediction.rms.tolist(),
               "relative_rms": self.prediction.relative_rms.tolist()}
        if self.true_beta is not None:
            err = np.abs(self.estimate.beta - self.true_beta)
            out["max_error_in_std"] = float(np.max(err / self.estimate.std))
        return out

    def to_markdown(self) -> str:
        """A Markdown section: excitation, estimates with standard deviations, validation."""
        s = self.summary()
        lines = ["## Dynamic identification", "",
                 f"Base parameters: {s['rank']} of {s['parameters']} standard parameters "
                 f"(QR with column pivoting, rank tolerance {self.base.rtol:g}).", "",
                 f"Excitation: Fourier series, condition number {s['condition_initial']:.3g} → "
                 f"{s['condition']:.3g} (optimised), largest use of a limit "
                 f"{s['limit_ratio']:.3f}.", "",
                 f"Estimate ({s['method'].upper()}):", "",
                 "| parameter | estimate | std | true |", "|---|---|---|---|"]
        for k, name in enumerate(self.base.base_names):
            true = "" if self.true_beta is None else f"{self.true_beta[k]:.6g}"
            lines.append(f"| `{name}` | {self.estimate.beta[k]:.6g} | {self.estimate.std[k]:.3g} "
                         f"| {true} |")
        lines += ["", "Held-out torque prediction, RMS error per joint [N m]: "
                  + ", ".join(f"{x:.3g}" for x in s["rms"]) + " (relative: "
                  + ", ".join(f"{x:.2%}" for x in s["relative_rms"]) + ")", ""]
        return "\n".join(lines)

    def to_html(self) -> str:
        """The Markdown section as HTML (``markdown`` package when installed, else ``<pre>``)."""
        md = self.to_markdown()
        try:
            import markdown
        except ImportError:
            import html

            return f"<pre>{html.escape(md)}</pre>"
        return markdown.markdown(md, extensions=["tables"])


def identify(robot: Any, limits: Limits, *, template: Any = None, sensing: Sensing | None = None,
             method: str = "wls", harmonics: int = 5, period: float = 10.0, samples: int = 100,
             maxiter: int = 100, dt: float = 1e-3, law: Any = None, seed: int = 0,
             validation_seed: int = 1, backend: str = "auto") -> Identification:
    """Identify ``robot``'s base parameters from a simulated experiment (module notes).

    Parameters
    ----------
    robot : RobotModel
        The simulated, "true" robot.
    limits : Limits
        Joint limits of the excitation.
    template : RobotModel, optional
        The structure the identification assumes (its regressor); default ``robot``.
    sensing : Sensing, optional
        Encoders, torque noise, filter; ``None``: noise-free, exact accelerations.
    method : {"wls", "ols"}
    harmonics, period, samples, maxiter, seed
        The excitation (:func:`~roboctrl.identification.excitation.optimise_excitation`).
    validation_seed : int
        Seed of the random held-out excitation.
    """
    template = robot if template is None else template
    if template.n != robot.n:
        raise DimensionError(f"template: expected {robot.n} joints like the robot, got {template.n}")
    if method not in ("ols", "wls"):
        raise ParameterError(f"method: expected 'ols' or 'wls', got {method!r}")
    base = base_parameters(template)
    exc: Excitation = optimise_excitation(template, limits, harmonics=harmonics, period=period,
                                          samples=samples, base=base, seed=seed, maxiter=maxiter)
    data = run_experiment(robot, exc.reference, sensing=sensing, law=law, dt=dt, backend=backend)
    W, tau = regressor_data(template, base, data)
    est = estimate(W, tau, method, names=base.base_names)
    held = random_excitation(limits, harmonics=harmonics, period=period, seed=validation_seed)
    vsensing = None if sensing is None else _reseeded(sensing, validation_seed)
    vdata = run_experiment(robot, held, sensing=vsensing, law=law, dt=dt, backend=backend)
    pred = predict(template, base, est.beta, vdata)
    true = None
    if len(robot.parameters) == base.size and tuple(robot.parameter_names) == base.names:
        true = base.beta(robot.parameters)
    model = identified_model(template, base, est.beta)
    return Identification(base=base, excitation=exc, estimate=est, true_beta=true,
                          prediction=pred, model=model)


def identified_model(template: Any, base: BaseParameters, beta: NDArray[np.float64]) -> Any:
    """The identified model in the template's own class where it can take the estimate:
    the 2R with :math:`a_1 \\dots a_5` (:func:`identified_planar2r`); a URDF robot with
    standard parameters of base set :math:`\\hat\\beta` nearest to its own
    (:meth:`BaseParameters.standard`; ``robot.with_parameters(parameters=...)``, refused
    when they are no rigid bodies); else :class:`IdentifiedModel`."""
    from ..models.planar2r import Planar2R

    if isinstance(template, Planar2R) and base.rank == base.size:
        return identified_planar2r(template, beta)
    if hasattr(template, "inertial_parameters"):
        try:
            return template.with_parameters(parameters=base.standard(beta, template.parameters))
        except ValueError:  # not a rigid body (ParameterError): keep the estimate as it is
            pass
    return IdentifiedModel(template, base, beta)


def _reseeded(sensing: Sensing, seed: int) -> Sensing:
    from dataclasses import replace

    return replace(sensing, seed=sensing.seed + 1000 + seed)
