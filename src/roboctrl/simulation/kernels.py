"""Deprecated: the kernels live with their parts now (see :mod:`roboctrl.kernel`).

Each model, law and reference owns its compiled form beside its numpy method
(``model.kernel()``, ``law.kernel(n)``, ``reference.kernel()``); the loops are in
:mod:`roboctrl.simulation.loop` and :mod:`roboctrl.simulation.lanes`. Of this module's old
names, :func:`model_kernels` still works (with a :class:`DeprecationWarning`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._deprecated import warn_moved

__all__ = ["model_kernels"]

_NAMES = ("inertia", "coriolis_matrix", "gravity", "friction", "forward_kinematics",
          "jacobian", "jacobian_dot", "regressor")


def model_kernels(model: Any) -> tuple[dict[str, Any], np.ndarray]:
    """``(kernels, p)``: the kernels of a model with a compiled form, and its
    parameter vector; deprecated, use ``model.kernel()`` (a
    :class:`~roboctrl.kernel.ModelKernel`)."""
    warn_moved("roboctrl.simulation.kernels.model_kernels(model)", "model.kernel()")
    k = model.kernel()
    # the compiled functions themselves: callable from Python with the old signature
    # ``f(*args, p, out)`` (a generated or URDF kernel's ``py_func`` is only a stub around
    # machine code, not plain Python)
    fns = {name: getattr(k, name) for name in _NAMES if getattr(k, name) is not None}
    return fns, k.p
