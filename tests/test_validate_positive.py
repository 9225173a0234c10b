"""`_validate.as_positive`: the scalar fast path gives what the array path gives."""

import math

import numpy as np
import pytest

from roboctrl._validate import as_positive
from roboctrl.errors import DimensionError, ParameterError


@pytest.mark.parametrize("x", [2, 2.5, 1e-300, 1e300])
def test_a_python_number_comes_back_as_the_array_path_gives_it(x):
    fast = as_positive("t_final", x, shape=())
    slow = as_positive("t_final", np.array([x], dtype=float), shape=(1,))[0]
    assert fast.shape == () and fast.dtype == np.float64 and float(fast) == float(slow)


@pytest.mark.parametrize("x, error", [(0, ParameterError), (-1.0, ParameterError),
                                      (math.nan, DimensionError), (math.inf, DimensionError),
                                      (-math.inf, DimensionError)])
def test_bad_numbers_are_named(x, error):
    with pytest.raises(error, match="^dt: expected"):
        as_positive("dt", x, shape=())


def test_zero_is_allowed_when_not_strict_and_a_shape_is_still_checked():
    assert float(as_positive("delay", 0, strict=False)) == 0.0
    with pytest.raises(DimensionError, match="expected shape"):
        as_positive("dt", 1.0, shape=(2,))
