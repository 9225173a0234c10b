"""Physical consistency of a rigid body's inertial data (mass and rotational inertia).

A rigid body of mass :math:`m` and rotational inertia :math:`I_c` about its centre of mass
is physical when

.. math::

    m > 0, \\qquad I_c = I_c^T, \\qquad I_c \\succeq 0, \\qquad
    \\lambda_i + \\lambda_j \\ge \\lambda_k \\ \\ (\\{i, j, k\\} = \\{1, 2, 3\\}),

with :math:`\\lambda_{1,2,3}` the principal moments (the eigenvalues of :math:`I_c`). The
triangle inequality says that the second moment of the mass distribution,
:math:`\\Sigma = \\tfrac12\\operatorname{tr}(I_c)\\,\\mathbb 1 - I_c = \\int r r^T dm`, is
positive semi-definite (it implies :math:`I_c \\succeq 0`); see Traversaro, Brossette,
Escande & Nori, "Identification of fully physical consistent inertial parameters using
optimization on manifolds", IROS 2016, and Wensing, Kim & Slotine, "Linear matrix
inequalities for physically consistent inertial parameter identification", RA-L 2018.
Both inequalities are invariant under a rotation of the axes, so :math:`I_c` may be given
in any orientation (a URDF's ``<inertial><origin rpy>`` frame).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._validate import describe
from ..errors import ParameterError

__all__ = ["check_rigid_body"]

#: relative tolerance of the symmetry, definiteness and triangle tests
RTOL = 1e-9


def check_rigid_body(where: str, mass: float, inertia: ArrayLike, *,
                     error: type[Exception] = ParameterError, scale: float = 0.0) -> None:
    """Raise ``error`` naming ``where`` (e.g. ``"robot.urdf: link 'link2'"``) unless the
    body of mass ``mass`` and rotational inertia ``inertia`` (3×3, about the centre of
    mass) is physical (module notes).

    The tests allow a relative error of :data:`RTOL` of the largest principal moment, or
    of ``scale`` when larger (the magnitude of the terms ``inertia`` was computed from).

    >>> check_rigid_body("rod", 2.0, np.diag([0.1, 0.1, 0.0]))
    >>> check_rigid_body("disc", 1.0, np.diag([0.1, 0.1, 0.3]))
    Traceback (most recent call last):
    ...
    roboctrl.errors.ParameterError: disc has principal moments of inertia [0.1, 0.1, 0.3] \
that violate the triangle inequality (0.3 > 0.1 + 0.1; each must be at most the sum of \
the other two)
    """
    m = float(mass)
    if not (np.isfinite(m) and m > 0):
        raise error(f"{where} needs a positive mass (finite, > 0), got {mass!r}")
    I = np.asarray(inertia, dtype=float)
    if I.shape != (3, 3) or not np.all(np.isfinite(I)):
        raise error(f"{where}: expected a finite 3×3 inertia matrix, got {describe(I)}")
    big = max(float(np.abs(I).max()), float(scale))
    tol = RTOL * big
    if np.abs(I - I.T).max() > tol:
        raise error(f"{where} has an inertia matrix that is not symmetric: {describe(I)}")
    lam = np.linalg.eigvalsh(0.5 * (I + I.T))
    if lam[0] < -tol:
        raise error(f"{where} has a rotational inertia about its centre of mass that is not "
                    f"positive semi-definite (eigenvalues {describe(lam)})")
    # λ sorted ascending: the only inequality that can fail is λ3 ≤ λ1 + λ2
    if lam[2] > lam[0] + lam[1] + tol:
        raise error(f"{where} has principal moments of inertia {describe(lam)} that violate "
                    f"the triangle inequality ({lam[2]:.4g} > {lam[0]:.4g} + {lam[1]:.4g}; "
                    f"each must be at most the sum of the other two)")
