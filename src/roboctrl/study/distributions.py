"""Distributions of sampled gains and model parameters for Monte-Carlo studies.

Every distribution draws by inverse transform: a value is :meth:`Distribution.ppf` of a
uniform number :math:`u \\in (0, 1)`, so a study is reproducible from its seed alone and
the extremes a distribution can reach are known before anything runs (the quantiles
:math:`10^{-12}` and :math:`1 - 10^{-12}` are checked against the robot and the law).

``base`` is the nominal value of the quantity (the robot's parameter, the law's gain
entry): :func:`relative` perturbs around it, the others ignore it.

>>> d = uniform(0.8, 1.2)
>>> float(d.ppf(0.25, base=1.0))
0.9
>>> float(relative(0.1).ppf(1.0, base=2.0))
2.2
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr, ndtri

from ..errors import ParameterError

__all__ = ["Distribution", "normal", "uniform", "lognormal", "relative", "from_spec"]

#: quantiles probed before a study runs (the reachable extremes)
EXTREME_QUANTILES = (1e-12, 0.5, 1.0 - 1e-12)


def _finite(name: str, x) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a finite number, got {x!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name}: expected a finite number, got {x!r}")
    return v


class Distribution:
    """A scalar distribution sampled by inverse transform (see the module docstring)."""

    def ppf(self, u: ArrayLike,  # pragma: no cover - abstract
            base: ArrayLike | None = None) -> float | NDArray[np.float64]:
        """The quantile function at ``u`` (array-like in [0, 1])."""
        raise NotImplementedError

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...] | None = None,
               base: ArrayLike | None = None) -> float | NDArray[np.float64]:
        """Draws from ``rng`` (a :class:`numpy.random.Generator`)."""
        return self.ppf(rng.random(size), base)


@dataclass(frozen=True)
class normal(Distribution):
    """Normal :math:`\\mathcal N(\\mu, \\sigma^2)`, optionally truncated to ``[low, high]``.

    Give ``std`` (:math:`\\sigma \\ge 0`) or ``variance`` (:math:`\\sigma^2 \\ge 0`). The
    truncated law is sampled exactly, :math:`x = \\mu + \\sigma\\Phi^{-1}(\\Phi(a) +
    u(\\Phi(b) - \\Phi(a)))` with :math:`a, b` the standardised bounds.

    >>> float(normal(1.0, 0.1).ppf(0.5))
    1.0
    >>> normal(0.0, variance=-1.0)
    Traceback (most recent call last):
    ...
    roboctrl.errors.ParameterError: normal: expected a non-negative variance, got variance = -1.0
    """

    mean: float = 0.0
    std: float | None = None
    variance: float | None = None
    low: float = -math.inf
    high: float = math.inf

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("mean", _finite("normal: mean", self.mean))
        if (self.std is None) == (self.variance is None):
            raise ParameterError("normal: give exactly one of std and variance, got "
                                 f"std = {self.std!r}, variance = {self.variance!r}")
        if self.variance is not None:
            var = _finite("normal: variance", self.variance)
            if var < 0:
                raise ParameterError(f"normal: expected a non-negative variance, got "
                                     f"variance = {self.variance!r}")
            set_("variance", var)
            set_("std", math.sqrt(var))
        else:
            std = _finite("normal: std", self.std)
            if std < 0:
                raise ParameterError(f"normal: expected a non-negative std (variance = std²), "
                                     f"got std = {self.std!r}")
            set_("std", std)
            set_("variance", std * std)
        low, high = float(self.low), float(self.high)
        if math.isnan(low) or math.isnan(high) or not low < high:
            raise ParameterError(f"normal: expected low < high, got low = {self.low!r}, "
                                 f"high = {self.high!r}")
        if not low <= self.mean <= high and self.std == 0:
            raise ParameterError(f"normal: the mean {self.mean} lies outside [low, high] = "
                                 f"[{low}, {high}] and std = 0")
        set_("low", low)
        set_("high", high)

    def ppf(self, u: ArrayLike, base: ArrayLike | None = None) -> float | NDArray[np.float64]:
        u = np.asarray(u, float)
        if self.std == 0:
            return np.full(u.shape, self.mean)[()]
        a = ndtr((self.low - self.mean) / self.std)
        b = ndtr((self.high - self.mean) / self.std)
        p = np.clip(a + u * (b - a), 1e-300, 1.0 - 1e-16)
        return np.clip(self.mean + self.std * ndtri(p), self.low, self.high)[()]


@dataclass(frozen=True)
class uniform(Distribution):
    """Uniform on :math:`[low, high]`: :math:`x = low + u\\,(high - low)`."""

    low: float
    high: float

    def __post_init__(self):
        low, high = _finite("uniform: low", self.low), _finite("uniform: high", self.high)
        if not low <= high:
            raise ParameterError(f"uniform: expected low ≤ high, got low = {low}, high = {high}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)

    def ppf(self, u: ArrayLike, base: ArrayLike | None = None) -> float | NDArray[np.float64]:
        return (self.low + np.asarray(u, float) * (self.high - self.low))[()]


@dataclass(frozen=True)
class lognormal(Distribution):
    """Log-normal: :math:`\\ln x \\sim \\mathcal N(\\ln(\\text{median}), \\sigma^2)`, positive."""

    median: float
    sigma: float

    def __post_init__(self):
        med, sig = _finite("lognormal: median", self.median), _finite("lognormal: sigma",
                                                                       self.sigma)
        if med <= 0:
            raise ParameterError(f"lognormal: expected a positive median, got {med}")
        if sig < 0:
            raise ParameterError(f"lognormal: expected a non-negative sigma (the std of ln x), "
                                 f"got {sig}")
        object.__setattr__(self, "median", med)
        object.__setattr__(self, "sigma", sig)

    def ppf(self, u: ArrayLike, base: ArrayLike | None = None) -> float | NDArray[np.float64]:
        p = np.clip(np.asarray(u, float), 1e-300, 1.0 - 1e-16)
        return (self.median * np.exp(self.sigma * ndtri(p)))[()]


@dataclass(frozen=True)
class relative(Distribution):
    """A relative error around the nominal value ``base``: :math:`x = base\\,(1 + \\epsilon)`.

    ``kind="uniform"``: :math:`\\epsilon \\sim U(-f, f)` (":math:`\\pm 100 f\\,\\%`");
    ``kind="normal"``: :math:`\\epsilon \\sim \\mathcal N(0, f^2)` truncated to
    :math:`(-1, \\infty)`, so the sign of the nominal value is kept.
    """

    fraction: float
    kind: str = "uniform"

    def __post_init__(self):
        f = _finite("relative: fraction", self.fraction)
        if f < 0:
            raise ParameterError(f"relative: expected a non-negative fraction, got {f}")
        if self.kind not in ("uniform", "normal"):
            raise ParameterError(f"relative: kind: expected 'uniform' or 'normal', got "
                                 f"{self.kind!r}")
        object.__setattr__(self, "fraction", f)

    def ppf(self, u: ArrayLike, base: ArrayLike | None = None) -> float | NDArray[np.float64]:
        if base is None:
            raise ParameterError("relative: needs the nominal value (base)")
        u = np.asarray(u, float)
        if self.kind == "uniform":
            eps = self.fraction * (2.0 * u - 1.0)
        else:
            eps = normal(0.0, self.fraction, low=-1.0).ppf(u)
        return (np.asarray(base, float) * (1.0 + eps))[()]


_KINDS = {
    "normal": (normal, ("mean", "std", "variance", "low", "high")),
    "uniform": (uniform, ("low", "high")),
    "lognormal": (lognormal, ("median", "sigma")),
    "relative": (relative, ("fraction", "kind")),
}


def from_spec(path: str, table: dict) -> Distribution:
    """Build a distribution from a TOML table such as ``{dist = "normal", mean = 1, std = 0.1}``.

    Errors are :class:`~roboctrl.errors.ParameterError` messages that start with ``path``.

    >>> from_spec("sweep.perturbations.m2", {"dist": "relative", "fraction": 0.2})
    relative(fraction=0.2, kind='uniform')
    """
    if not isinstance(table, dict):
        raise ParameterError(f"{path}: expected a table with dist = ..., got {table!r}")
    kind = table.get("dist")
    if kind not in _KINDS:
        raise ParameterError(f"{path}.dist: expected one of {sorted(_KINDS)}, got {kind!r}")
    cls, keys = _KINDS[kind]
    kw = {}
    for k, v in table.items():
        if k == "dist":
            continue
        if k not in keys:
            raise ParameterError(f"{path}.{k}: unknown key for a {kind} distribution; expected "
                                 f"some of {list(keys)}")
        kw[k] = v
    try:
        return cls(**kw)
    except TypeError as exc:
        raise ParameterError(f"{path}: {exc}") from None
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from None
