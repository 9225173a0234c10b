"""Validation at the boundary: turn user input into checked float arrays.

Each helper raises a :mod:`roboctrl.errors` exception whose message names the argument,
the expected shape or property and what was received.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, DTypeLike, NDArray

from .errors import DimensionError, GainError, ParameterError

__all__ = [
    "as_array",
    "as_vector",
    "as_square",
    "as_gain",
    "as_matrix_gain",
    "as_positive",
    "check_finite",
    "describe",
    "elide",
]


def elide(text: str, limit: int = 120) -> str:
    """``text`` cut to about ``limit`` characters, saying how long it was.

    >>> elide("x" * 1000, 40)
    'xxxxxxxxxxxxxxxxxxxxx… (1000 characters)'
    """
    text = str(text)
    if len(text) <= limit:
        return text
    tail = f"… ({len(text)} characters)"
    return text[:max(8, limit - len(tail))] + tail


def describe(x: Any) -> str:
    """A short, readable rendering of a received value for error messages."""
    try:
        a = np.asarray(x, dtype=object) if not isinstance(x, np.ndarray) else x
        if a.size > 16:
            return f"an array of shape {a.shape}"
        if a.dtype.kind in "USaO" and any(isinstance(v, str | bytes) for v in a.flat):
            return elide(repr(x))
        a = np.asarray(x)
        text = np.array2string(a if a.dtype.kind == "c" else np.asarray(x, dtype=float),
                               precision=4, separator=", ", max_line_width=10_000)
        return elide(" ".join(text.split()))
    except (TypeError, ValueError, OverflowError):
        return elide(repr(x))


def as_array(name: str, x: ArrayLike, dtype: DTypeLike = float) -> NDArray[Any]:
    """Convert to a float array, naming ``name`` if that is impossible.

    Text is refused, not read as a number (``"100"`` is a string, not 100).

    >>> as_array("Kp", ["1", "2"])
    Traceback (most recent call last):
    ...
    roboctrl.errors.DimensionError: Kp: expected numbers, got a string in ['1', '2']
    """
    if isinstance(x, np.ndarray) and x.dtype.kind in "fiub":
        return np.asarray(x, dtype=dtype)
    try:
        a = np.asarray(x)
        if a.dtype.kind in "USa" or (a.dtype.kind == "O" and any(
                isinstance(v, str | bytes) for v in a.flat)):
            what = "a string" if isinstance(x, str | bytes) else "a string in"
            raise DimensionError(f"{name}: expected numbers, got {what} {describe(x)}")
        return a.astype(dtype, copy=False)
    except (TypeError, ValueError, OverflowError) as exc:
        if isinstance(exc, DimensionError):
            raise
        raise DimensionError(f"{name}: expected numbers, got {describe(x)}") from exc


#: arrays up to this size are checked value by value in Python (0.3 µs for a 2-vector against
#: 3 µs for ``np.all(np.isfinite(a))``: the check runs on every model call of a numpy-path step)
_SMALL = 64


def check_finite(name: str, a: NDArray[Any]) -> NDArray[Any]:
    """Raise if ``a`` holds NaN or infinity."""
    if type(a) is np.ndarray and a.size <= _SMALL and a.dtype.kind in "fiub" \
            and a.dtype.itemsize <= 8:  # (a long double beyond float64's range is finite)
        ok = all(map(math.isfinite, a.ravel().tolist()))
    else:
        ok = bool(np.isfinite(a).all())
    if not ok:
        raise DimensionError(f"{name}: expected finite values, got {describe(a)}")
    return a


def as_vector(name: str, x: ArrayLike, n: int, *, batch: bool = True) -> NDArray[np.float64]:
    """A float array of shape ``(..., n)`` (``(n,)`` when ``batch`` is False)."""
    a = check_finite(name, as_array(name, x))
    if a.ndim == 0 or a.shape[-1] != n or (not batch and a.ndim != 1):
        want = f"(..., {n})" if batch else f"({n},)"
        raise DimensionError(f"{name}: expected shape {want}, got shape {a.shape}")
    return a


def as_square(name: str, x: ArrayLike, n: int) -> NDArray[np.float64]:
    """A float array of shape ``(..., n, n)``."""
    a = check_finite(name, as_array(name, x))
    if a.ndim < 2 or a.shape[-2:] != (n, n):
        raise DimensionError(f"{name}: expected shape (..., {n}, {n}), got shape {a.shape}")
    return a


def as_matrix_gain(name: str, x: ArrayLike, n: int) -> NDArray[np.float64]:
    """A gain of shape ``(..., n, n)`` from a scalar (:math:`kI`), a vector of ``n``
    diagonal entries, or a matrix (leading axes: a batch); no symmetry required."""
    a = check_finite(name, as_array(name, x))
    if a.ndim == 0:
        return a * np.eye(n)
    if a.ndim == 1 and a.shape[0] == n:
        return np.diag(a)
    if a.ndim == 1 or a.shape[-2:] != (n, n):
        raise DimensionError(
            f"{name}: expected a scalar, a vector of {n} diagonal entries or an {n}×{n} "
            f"matrix, got shape {a.shape}"
        )
    return a


def as_gain(
    name: str, x: ArrayLike, n: int, *, definite: str = "positive"
) -> NDArray[np.float64]:
    """A symmetric gain of shape ``(..., n, n)``.

    A scalar ``k`` means ``k I``; a vector of length ``n`` means ``diag(k)``; a matrix is
    taken as is. Leading axes are a batch of gain sets. ``definite`` is ``"positive"``
    (symmetric positive definite), ``"semi"`` (symmetric positive semi-definite) or
    ``"none"`` (symmetry only).

    >>> as_gain("Kp", 2.0, 2)
    array([[2., 0.],
           [0., 2.]])
    """
    a = as_matrix_gain(name, x, n)
    if not np.allclose(a, np.swapaxes(a, -1, -2), rtol=1e-10, atol=1e-12):
        raise GainError(f"{name}: expected a symmetric {n}×{n} matrix, got {describe(a)}")
    if definite != "none":
        eig = np.linalg.eigvalsh(a)
        bad = eig <= 0 if definite == "positive" else eig < -1e-12 * max(1.0, np.abs(eig).max())
        if np.any(bad):
            what = "positive definite" if definite == "positive" else "positive semi-definite"
            raise GainError(
                f"{name}: expected a symmetric {what} {n}×{n} matrix, got {describe(a)} "
                f"with eigenvalues {describe(eig)}"
            )
    a = 0.5 * (a + np.swapaxes(a, -1, -2))
    a.setflags(write=False)
    return a


def as_positive(
    name: str, x: ArrayLike, shape: Iterable[int] | None = None, *, strict: bool = True
) -> NDArray[np.float64]:
    """A float array of positive (or non-negative) entries, optionally of a given shape."""
    if type(x) in (float, int) and (shape is None or tuple(shape) == ()) \
            and math.isfinite(x) and (x > 0 if strict else x >= 0):
        return np.asarray(float(x))  # the common case, without the array checks
    a = check_finite(name, as_array(name, x))
    if shape is not None and a.shape != tuple(shape):
        raise DimensionError(f"{name}: expected shape {tuple(shape)}, got shape {a.shape}")
    bad = a <= 0 if strict else a < 0
    if np.any(bad):
        sign = "positive" if strict else "non-negative"
        raise ParameterError(f"{name}: expected {sign} values, got {describe(a)}")
    return a
