"""check_finite: the value-by-value test of small arrays agrees with numpy's on both sides
of its size limit, for every dtype kind it takes, and leaves the rest to numpy."""

import numpy as np
import pytest

from roboctrl._validate import _SMALL, check_finite
from roboctrl.errors import DimensionError


@pytest.mark.parametrize("size", [0, 1, 2, _SMALL, _SMALL + 1])
@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.int64, np.uint8, np.bool_])
def test_small_and_large_arrays_agree_with_numpy(size, dtype):
    a = np.arange(size).astype(dtype)
    assert check_finite("x", a) is a
    if a.dtype.kind == "f" and size:
        for bad in (np.nan, np.inf, -np.inf):
            b = a.copy()
            b[-1] = bad
            with pytest.raises(DimensionError, match="^x: expected finite values"):
                check_finite("x", b)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_scalar_and_a_nested_array(bad):
    assert check_finite("x", np.array(2.5)) is not None
    with pytest.raises(DimensionError, match="^g0: expected finite values"):
        check_finite("g0", np.array(bad))
    m = np.zeros((3, 4))
    m[2, 1] = bad
    with pytest.raises(DimensionError):
        check_finite("M", m)


def test_what_the_value_by_value_test_cannot_read_goes_to_numpy():
    huge = np.array([np.longdouble("1e400")])  # finite, beyond float64's range
    if np.isfinite(huge).all() and huge.dtype.itemsize > 8:
        assert check_finite("x", huge) is huge
    class Sub(np.ndarray):
        pass

    with pytest.raises(DimensionError):  # a subclass: numpy's test
        check_finite("x", np.array([[1.0, np.nan]]).view(Sub))
    with pytest.raises(DimensionError):
        check_finite("z", np.array([1.0 + 0j, complex(0, np.inf)]))
    assert check_finite("z", np.array([1.0 + 2j])) is not None
