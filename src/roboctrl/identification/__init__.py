"""Dynamic identification: base parameters, excitation, estimation and validation.

The pipeline of Swevers et al. (1997) and Gautier (1997) on every model of roboctrl:

* :mod:`.base` — the base (identifiable) parameters of any regressor, numerically (QR
  with column pivoting, stated rank tolerance) with the map :math:`\\beta = T a`; the
  symbolic models' minimal coefficients are already a base set;
* :mod:`.excitation` — Fourier-series excitations
  (:class:`~roboctrl.trajectory.fourier.FourierSeries`) optimised for the condition
  number of the stacked base regressor under joint limits;
* :mod:`.measurement` — encoders, torque noise, zero-phase filtering and differentiation;
  a simulated experiment;
* :mod:`.estimation` — OLS and WLS with the standard deviation of every estimate;
* :mod:`.consistent` — physically consistent estimates in the full link parameters
  (every pseudo-inertia positive semidefinite; a semidefinite program, ``sdp`` extra);
* :mod:`.model` — the identified model, usable by any law;
* :mod:`.validation` — torque prediction on held-out data, and the whole pipeline
  :func:`identify`.
"""

from .base import (
    RANK_RTOL,
    BaseParameters,
    base_parameters,
    random_states,
    span_ranks,
    stack_regressor,
    symbolic_base,
)
from .consistent import ConsistentEstimate, consistent_estimate, pseudo_inertia
from .estimation import Estimate, estimate, ols, wls
from .excitation import Excitation, Limits, condition_number, fourier_basis, optimise_excitation
from .measurement import Measurements, Sensing, ideal_measurements, measure, run_experiment
from .model import IdentifiedModel, IdentifiedPlanar2R, identified_planar2r
from .validation import (
    Identification,
    Prediction,
    identified_model,
    identify,
    predict,
    regressor_data,
)

__all__ = [
    "RANK_RTOL", "BaseParameters", "base_parameters", "random_states", "span_ranks",
    "stack_regressor", "symbolic_base",
    "Estimate", "estimate", "ols", "wls",
    "ConsistentEstimate", "consistent_estimate", "pseudo_inertia",
    "Excitation", "Limits", "condition_number", "fourier_basis", "optimise_excitation",
    "Measurements", "Sensing", "ideal_measurements", "measure", "run_experiment",
    "IdentifiedModel", "IdentifiedPlanar2R", "identified_planar2r",
    "Identification", "Prediction", "identify", "identified_model", "predict", "regressor_data",
]
