"""Symbolic modelling: from a Denavit–Hartenberg table to M, S, g, the regressor and code.

:func:`derive` takes a serial arm of revolute and prismatic joints (standard DH,
:mod:`roboctrl.models.robots` conventions) and returns a frozen :class:`SymbolicModel`
holding, in SymPy form, the inertia matrix (formulary §8, kinetic energy
:math:`T = \\tfrac12 \\dot q^T M(q) \\dot q`), the Christoffel symbols and the
factorisation (formulary §9; corrections "Planar 2R")

.. math::

    c_{ijk} = \\tfrac12\\Big(\\frac{\\partial M_{ij}}{\\partial q_k}
        + \\frac{\\partial M_{ik}}{\\partial q_j} - \\frac{\\partial M_{jk}}{\\partial q_i}\\Big),
    \\qquad S_{ij}(q, \\dot q) = \\sum_k c_{ijk}\\,\\dot q_k ,

the gravity torque :math:`g(q) = (\\partial U_g/\\partial q)^T` with
:math:`U_g = -\\sum_i m_i\\, g_0^T p_{ci}(q)`, the direct kinematics :math:`p(q)`, the
Jacobian :math:`J = \\partial p/\\partial q` and :math:`\\dot J(q, \\dot q)`, and the linear
parametrisation (formulary §12)

.. math::

    Y(q, \\dot q, \\dot q_r, \\ddot q_r)\\, a = M(q)\\ddot q_r + S(q, \\dot q)\\dot q_r + g(q)
        [+ F_v \\dot q_r]

with a **minimal** vector :math:`a` of dynamic coefficients, each an explicit polynomial in
the physical parameters (for the planar 2R of the course: :math:`a_1 \\dots a_5`).

How it is derived (fast: the UR5 takes seconds)
-----------------------------------------------
Every kinematic quantity is a polynomial in :math:`s_i = \\sin q_i`, :math:`c_i = \\cos q_i`
(revolute) or :math:`q_i` (prismatic), kept reduced modulo :math:`s_i^2 + c_i^2 = 1`
(:math:`s_i^2 \\to 1 - c_i^2`), so that distinct monomials are linearly independent
functions. The dynamics are linear in the barycentric parameters of each link
:math:`(m_i,\\ m_i r_{ci},\\ I_{O,i} = I_{c,i} + m_i(r^T r E - r r^T))`, expressed in the
frame of the link, and :math:`M = \\sum_i m_i J_{Oi}^T J_{Oi} + 2\\,\\mathrm{sym}(J_{Oi}^T
R_i S(m_i r_{ci})^T R_i^T J_{\\omega i}) + J_{\\omega i}^T R_i I_{O,i} R_i^T J_{\\omega i}`.
The coefficients of the monomials of :math:`M` (upper triangle, row by row) and of
:math:`g` are polynomials in the physical parameters; a maximal linearly independent
subset of them (exact rational elimination, in that order) is the coefficient vector
:math:`a`, and every entry is rewritten as :math:`M = \\sum_k a_k M_k(q)`,
:math:`g = \\sum_k a_k g_k(q)`. Because the monomials are independent functions and
:math:`(M, g)` determine the dynamics, the columns of :math:`Y` are linearly independent:
the vector is minimal.

Numbers in the table are made exact: lengths become decimal rationals, angles become
rational points of the unit circle (exact multiples of :math:`\\pi/2` exactly, others to
:math:`10^{-16}`), so cancellations are exact. Numeric link data become *parameters*
(symbols ``m1``, ``cx1``, ``Izz1`` … with default values); entries that are zero stay
structural zeros. A numeric gravity vector becomes :math:`g_0 u` with the unit direction
:math:`u` fixed and :math:`g_0` a parameter.

Kinematics: :attr:`SymbolicModel.p` / ``forward_kinematics`` is the origin of the last DH
frame, ``(x, y)`` for a *planar chain* (all joints revolute about axes parallel to the base
z, like :class:`~roboctrl.models.Planar2R`) and ``(x, y, z)`` otherwise; ``pose`` and
``geometric_jacobian`` give the full frame and :math:`[v; \\omega]` in the base frame.

Code generation
---------------
:meth:`SymbolicModel.numeric` generates Python source with common-subexpression
elimination (``sympy.cse``): vectorised numpy functions (leading batch axes) for the model
protocol, and scalar kernels (``math`` only, numba-compatible, outputs preallocated) for
the compiled fast path, see :meth:`GeneratedModel.compiled_kernels`. The physical
parameters travel in a vector ``p``. The source is cached on disk (directory
``$ROBOCTRL_CACHE``, default ``~/.cache/roboctrl``) under a hash of the model's structure,
so another process (or another parameter set of the same structure) does not derive again
(:func:`roboctrl._cache.generated_module`, the one cache of generated modules). Its
compiled form, :meth:`GeneratedModel.kernel`, jits those kernels for
:func:`roboctrl.simulate`.

Modules
-------
:mod:`.parsing` (DH rows, link data, gravity), :mod:`.ring` (the polynomial ring and its
trigonometric reduction), :mod:`.derivation` (kinematics, M, S, g, minimal coefficients,
regressor), :mod:`.codegen` (the generated module's source), :mod:`.model`
(:class:`SymbolicModel`, :func:`derive`, :func:`planar`, :func:`derive_robot`) and
:mod:`.generated` (:class:`GeneratedModel` and its kernel).
"""

from ..._cache import cache_dir
from .derivation import DERIVATIONS
from .generated import GeneratedModel
from .model import SymbolicModel, derive, derive_robot, planar

__all__ = [
    "derive",
    "derive_robot",
    "planar",
    "SymbolicModel",
    "GeneratedModel",
    "cache_dir",
    "DERIVATIONS",
]
