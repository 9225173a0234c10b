"""Least-squares estimates of the base parameters, with their standard deviations.

The stacked model :math:`\\tau = W\\beta + \\varepsilon` (``W`` of shape ``(N, n, r)``:
``N`` samples of the ``n × r`` base regressor; Swevers et al. 1997, §III; Gautier,
"Dynamic identification of robots with power model", ICRA 1997):

* **OLS**: :math:`\\hat\\beta = (W^TW)^{-1}W^T\\tau`,
  :math:`\\hat\\sigma^2 = \\|\\tau - W\\hat\\beta\\|^2/(Nn - r)`,
  :math:`\\mathrm{cov}\\,\\hat\\beta = \\hat\\sigma^2 (W^TW)^{-1}`.
* **WLS** (one noise level per joint): from the residuals
  :math:`r_i` of joint :math:`i`, :math:`\\hat\\sigma_i^2 = \\|r_i\\|^2/(N - h_i)` with
  :math:`h_i` the trace of the hat matrix :math:`H = W(W^TW)^{-1}W^T` (of the weighted
  regressor) over joint :math:`i`'s rows (so :math:`\\sum_i h_i = r` and every
  :math:`\\hat\\sigma_i^2` is unbiased at the right weights; iterated from the OLS
  residuals until the levels settle), then with :math:`\\Sigma = \\mathrm{diag}(\\hat\\sigma_i^2)` per row,
  :math:`\\hat\\beta = (W^T\\Sigma^{-1}W)^{-1}W^T\\Sigma^{-1}\\tau` and
  :math:`\\mathrm{cov}\\,\\hat\\beta = (W^T\\Sigma^{-1}W)^{-1}`.

The solves go through the SVD of the (weighted) regressor, so an ill-conditioned
excitation shows in :attr:`Estimate.condition` rather than in lost digits of the normal
equations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, check_finite
from ..errors import DimensionError, ParameterError

__all__ = ["Estimate", "ols", "wls", "estimate"]


@dataclass(frozen=True)
class Estimate:
    """A least-squares estimate.

    Attributes
    ----------
    beta, std : numpy.ndarray (r,)
        The estimate and the standard deviation of every entry.
    covariance : numpy.ndarray (r, r)
    sigma : numpy.ndarray (n,)
        The noise level per joint (equal entries for OLS) [N m].
    residual : numpy.ndarray (N, n)
        :math:`\\tau - W\\hat\\beta`.
    condition : float
        Condition number of the (weighted) stacked regressor.
    method : str
        ``"ols"`` or ``"wls"``.
    names : tuple of str
    """

    beta: NDArray[np.float64]
    std: NDArray[np.float64]
    covariance: NDArray[np.float64]
    sigma: NDArray[np.float64]
    residual: NDArray[np.float64]
    condition: float
    method: str
    names: tuple[str, ...]

    @property
    def relative_std(self) -> NDArray[np.float64]:
        """:math:`\\sigma_{\\hat\\beta_k}/|\\hat\\beta_k|` (inf where the estimate is zero)."""
        with np.errstate(divide="ignore"):
            return self.std / np.abs(self.beta)

    def table(self, true: ArrayLike | None = None) -> list[dict]:
        """One dict per parameter: name, estimate, std (and the true value when given)."""
        rows = []
        for k, name in enumerate(self.names):
            row = {"name": name, "estimate": float(self.beta[k]), "std": float(self.std[k])}
            if true is not None:
                row["true"] = float(np.asarray(true, float)[k])
            rows.append(row)
        return rows


def _inputs(W, tau, names):
    W = check_finite("W", as_array("W", W))
    tau = check_finite("tau", as_array("tau", tau))
    if W.ndim == 2:
        W = W[:, None, :]
    if tau.ndim == 1:
        tau = tau[:, None]
    if W.ndim != 3 or tau.shape != W.shape[:2]:
        raise DimensionError(f"tau: expected shape {W.shape[:2]} (samples, joints) to match W "
                             f"of shape {W.shape}, got {tau.shape}")
    N, n, r = W.shape
    if N * n <= r:
        raise DimensionError(f"W: expected more rows (samples × joints = {N * n}) than "
                             f"parameters ({r})")
    names = tuple(f"beta{k + 1}" for k in range(r)) if names is None else tuple(names)
    if len(names) != r:
        raise DimensionError(f"names: expected {r} names, got {len(names)}")
    return W, tau, names


def _solve(A, y):
    """Least squares through the SVD: solution, (AᵀA)⁻¹, the hat diagonal, condition."""
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    if s[-1] <= s[0] * 1e-14:
        raise ParameterError(f"W: the stacked regressor is rank-deficient (condition "
                             f"{s[0] / max(s[-1], 1e-300):.3g}); use base parameters and a richer "
                             f"excitation")
    x = Vt.T @ ((U.T @ y) / s)
    inv = (Vt.T / s**2) @ Vt
    return x, inv, np.sum(U**2, axis=1), float(s[0] / s[-1])


def ols(W: ArrayLike, tau: ArrayLike, names: tuple[str, ...] | None = None) -> Estimate:
    """Ordinary least squares (module formulas).

    >>> import numpy as np
    >>> W = np.random.default_rng(0).standard_normal((50, 2, 3))
    >>> est = ols(W, W @ np.array([1.0, 2.0, 3.0]))
    >>> np.round(est.beta, 12).tolist()
    [1.0, 2.0, 3.0]
    """
    W, tau, names = _inputs(W, tau, names)
    N, n, r = W.shape
    beta, inv, _, cond = _solve(W.reshape(-1, r), tau.reshape(-1))
    res = tau - W @ beta
    s2 = float(np.sum(res**2) / (N * n - r))
    cov = s2 * inv
    return Estimate(beta=beta, std=np.sqrt(np.diag(cov)), covariance=cov,
                    sigma=np.full(n, np.sqrt(s2)), residual=res, condition=cond, method="ols",
                    names=names)


def wls(W: ArrayLike, tau: ArrayLike, names: tuple[str, ...] | None = None, *,
        iterations: int = 10) -> Estimate:
    """Weighted least squares, one noise level per joint (module formulas), the noise
    levels re-estimated from the weighted fit's residuals (and its hat matrix) until they
    settle (relative change below 1e-4, at most ``iterations`` fits)."""
    W, tau, names = _inputs(W, tau, names)
    N, n, r = W.shape
    w = np.ones(n)
    var = None
    for _ in range(iterations):
        beta, inv, hat, cond = _solve((W * w[None, :, None]).reshape(-1, r), (tau * w).reshape(-1))
        res = tau - W @ beta
        h = hat.reshape(N, n).sum(axis=0)
        new = np.sum(res**2, axis=0) / np.maximum(N - h, 1e-12)
        new = np.maximum(new, np.max(new) * 1e-24 + 1e-300)
        done = var is not None and np.all(np.abs(new / var - 1.0) < 1e-4)
        var = new
        if done:
            break
        w = 1.0 / np.sqrt(var)
    w = 1.0 / np.sqrt(var)
    beta, inv, _, cond = _solve((W * w[None, :, None]).reshape(-1, r), (tau * w).reshape(-1))
    return Estimate(beta=beta, std=np.sqrt(np.diag(inv)), covariance=inv, sigma=np.sqrt(var),
                    residual=tau - W @ beta, condition=cond, method="wls", names=names)


def estimate(W: ArrayLike, tau: ArrayLike, method: str = "wls",
             names: tuple[str, ...] | None = None) -> Estimate:
    """:func:`ols` or :func:`wls` by name."""
    if method == "ols":
        return ols(W, tau, names)
    if method == "wls":
        return wls(W, tau, names)
    raise ParameterError(f"method: expected 'ols' or 'wls', got {method!r}")
