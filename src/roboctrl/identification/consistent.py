"""Physically consistent estimates: every link's pseudo-inertia positive semidefinite.

A least-squares estimate of the base parameters may belong to no physical robot (a
negative mass, an inertia violating the triangle inequalities). Posed in the full
standard parameters of each link, :math:`\\pi_i = (m, h_x, h_y, h_z, I_{xx}, I_{xy},
I_{yy}, I_{xz}, I_{yz}, I_{zz})` (Pinocchio's order, :math:`h = m c`, :math:`I` about the
link frame's origin), physical consistency is the linear matrix inequality (Wensing, Kim
and Slotine, "Linear matrix inequalities for physically consistent inertial parameter
identification: a statistical perspective on the mass distribution", IEEE RA-L 3(1), 2018)

.. math::

    J_i(\\pi_i) = \\begin{pmatrix} \\tfrac12\\operatorname{tr}(I)\\,E_3 - I & h \\\\ h^T & m
    \\end{pmatrix} \\succeq 0 ,

so the estimate is the semidefinite program

.. math::

    \\min_\\pi\\ \\|\\Sigma^{-1/2}(W\\pi - \\tau)\\|^2 + \\lambda\\|\\pi - \\pi_0\\|^2
    \\quad\\text{s.t.}\\quad J_i(\\pi_i) \\succeq \\varepsilon E_4,\\ i = 1 \\dots n,

with :math:`W` the full (rank-deficient) stacked regressor, a small :math:`\\lambda` that
fixes the unidentifiable directions towards a prior :math:`\\pi_0` (default zero) and a
margin :math:`\\varepsilon \\ge 0`. The least-squares part is reduced to the
:math:`p \\times p` triangle of a QR factorisation of :math:`\\Sigma^{-1/2}W` first, so the
program's size does not grow with the samples. Solved by CVXPY (the ``sdp`` extra).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, check_finite
from ..errors import DimensionError, MissingDependencyError, ParameterError
from .base import BaseParameters

__all__ = ["ConsistentEstimate", "pseudo_inertia", "consistent_estimate"]


def pseudo_inertia(pi: ArrayLike) -> NDArray[np.float64]:
    """:math:`J(\\pi)` (4×4) of one link's ten standard parameters (module formula).

    >>> J = pseudo_inertia([2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0])
    >>> np.linalg.eigvalsh(J).round(6).tolist()
    [0.5, 0.5, 0.5, 2.0]
    """
    p = np.asarray(pi, dtype=float)
    m, h = p[0], p[1:4]
    I = np.array([[p[4], p[5], p[7]], [p[5], p[6], p[8]], [p[7], p[8], p[9]]])
    J = np.zeros((4, 4))
    J[:3, :3] = 0.5 * np.trace(I) * np.eye(3) - I
    J[:3, 3] = J[3, :3] = h
    J[3, 3] = m
    return J


@dataclass(frozen=True)
class ConsistentEstimate:
    """The consistent estimate.

    Attributes
    ----------
    pi : numpy.ndarray (p,)
        Standard parameters, every link's pseudo-inertia PSD.
    beta : numpy.ndarray (r,)
        :math:`T\\pi`, the base parameters they give.
    min_eigenvalues : numpy.ndarray (n,)
        The smallest eigenvalue of each :math:`J_i`.
    status : str
        The solver's status.
    """

    pi: NDArray[np.float64]
    beta: NDArray[np.float64]
    min_eigenvalues: NDArray[np.float64]
    status: str


def _cvxpy():
    try:
        import cvxpy
    except ImportError as exc:
        raise MissingDependencyError(
            "consistent_estimate needs CVXPY: pip install 'roboctrl[sdp]'", name="cvxpy",
            extra="sdp", feature="consistent_estimate") from exc
    return cvxpy


def consistent_estimate(W: ArrayLike, tau: ArrayLike, base: BaseParameters, *, links: int,
                        sigma: ArrayLike | None = None, prior: ArrayLike | None = None,
                        regularisation: float = 1e-6, margin: float = 0.0) -> ConsistentEstimate:
    """The semidefinite program of the module notes.

    Parameters
    ----------
    W : array (N, n, p)
        The *full* regressor stacked over the samples (the first ``10 links`` columns the
        links' standard parameters, any further ones, e.g. friction, unconstrained).
    tau : array (N, n)
    base : BaseParameters
        The base set of the same regressor (for :math:`\\beta = T\\pi`).
    links : int
        Number of links (10 parameters each).
    sigma : array (n,), optional
        Noise level per joint (weights); default 1.
    prior : array (p,), optional
        :math:`\\pi_0`; default zero.
    regularisation : float
        :math:`\\lambda` relative to the mean squared singular value of the weighted
        regressor.
    margin : float
        :math:`\\varepsilon`.
    """
    cp = _cvxpy()
    W = check_finite("W", as_array("W", W))
    tau = check_finite("tau", as_array("tau", tau))
    if W.ndim != 3 or tau.shape != W.shape[:2]:
        raise DimensionError(f"tau: expected shape {W.shape[:2]} to match W {W.shape}, got {tau.shape}")
    N, n, p = W.shape
    if p != base.size or 10 * links > p:
        raise DimensionError(f"W: expected {base.size} columns (the base set's) with 10 per link "
                             f"for {links} links, got {p}")
    s = np.ones(n) if sigma is None else check_finite("sigma", as_array("sigma", sigma))
    if s.shape != (n,) or np.any(s <= 0):
        raise ParameterError(f"sigma: expected {n} positive noise levels, got {s.tolist()}")
    if not regularisation > 0 or margin < 0:
        raise ParameterError(f"regularisation: expected > 0 and margin ≥ 0, got {regularisation!r}, "
                             f"{margin!r}")
    prior = np.zeros(p) if prior is None else check_finite("prior", as_array("prior", prior))
    A = (W / s[None, :, None]).reshape(-1, p)
    b = (tau / s).reshape(-1)
    Q, R = np.linalg.qr(A)
    c = Q.T @ b
    lam = regularisation * float(np.sum(R**2)) / p
    x = cp.Variable(p)
    cons = []
    for i in range(links):
        v = x[10 * i: 10 * i + 10]
        m, hx, hy, hz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz = (v[k] for k in range(10))
        half = 0.5 * (Ixx + Iyy + Izz)
        J = cp.bmat([[half - Ixx, -Ixy, -Ixz, hx], [-Ixy, half - Iyy, -Iyz, hy],
                     [-Ixz, -Iyz, half - Izz, hz], [hx, hy, hz, m]])
        cons.append(0.5 * (J + J.T) >> margin * np.eye(4))
    prob = cp.Problem(cp.Minimize(cp.sum_squares(R @ x - c) + lam * cp.sum_squares(x - prior)),
                      cons)
    prob.solve(solver=cp.CLARABEL if "CLARABEL" in cp.installed_solvers() else None)
    if x.value is None:
        raise ParameterError(f"W: the semidefinite program found no solution (status {prob.status})")
    pi = np.asarray(x.value, dtype=float)
    eig = np.array([np.linalg.eigvalsh(pseudo_inertia(pi[10 * i: 10 * i + 10]))[0]
                    for i in range(links)])
    return ConsistentEstimate(pi=pi, beta=base.beta(pi), min_eigenvalues=eig, status=str(prob.status))
