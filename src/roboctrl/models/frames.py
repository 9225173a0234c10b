"""The frames of every link of a serial arm, for drawing it in 3-D.

:func:`joint_frames` returns homogeneous transforms :math:`{}^0T_i(q)`, ``(..., m, 4, 4)``, of
the chain from the base (first) to the end effector (last); the polyline through their
origins is the arm, the joints sit on the origins of the frames before the last.

- a model with its own ``joint_frames(q)`` (a :class:`~roboctrl.models.urdf.URDFRobot`:
  the world, each joint, the end-effector frame);
- a planar chain with ``link_points(q)`` (the 2R, the planar nR): the plane :math:`z = 0`,
  frame :math:`i` at the distal end of link :math:`i`, rotated by the absolute link angle
  :math:`\\varphi_i = q_1 + \\dots + q_i` about :math:`z`;
- a :class:`~roboctrl.models.symbolic.SymbolicModel` (a standard DH table, Siciliano et
  al., *Robotics*, §2.8.2), or the generated model of one of the catalog's robots or of a
  ``planar(n)`` chain (its DH table found by the structural key): :math:`{}^0T_i = A_1 \\cdots A_i` with
  :math:`A_i = R_z(\\theta_i)\\,T_z(d_i)\\,T_x(a_i)\\,R_x(\\alpha_i)`, :math:`\\theta_i` (or
  :math:`d_i`) carrying :math:`q_i`; numbers from the model's defaults and ``values``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ModelError

__all__ = ["joint_frames", "dh_frames", "dh_chain"]


def _planar(points: np.ndarray) -> np.ndarray:
    """Frames in the plane z = 0 from the base, joint and tip points ``(..., k, 2)``."""
    seg = np.diff(points, axis=-2)
    phi = np.arctan2(seg[..., 1], seg[..., 0])  # φ_i, the absolute angle of link i
    phi = np.concatenate([np.zeros(phi.shape[:-1] + (1,)), phi], -1)
    c, s = np.cos(phi), np.sin(phi)
    T = np.zeros(points.shape[:-1] + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 1, 0], T[..., 1, 1] = c, -s, s, c
    T[..., 2, 2] = T[..., 3, 3] = 1.0
    T[..., :2, 3] = points
    return T


def dh_frames(model: Any, q: ArrayLike, **values: float) -> NDArray[np.float64]:
    """:math:`{}^0T_0 = I, {}^0T_1, \\dots, {}^0T_n` of a symbolic DH chain,
    ``(..., n + 1, 4, 4)``; ``values`` fill the parameters the model has no default for."""
    import sympy as sp

    n = model.n
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (n,):
        raise ModelError(f"q: expected {n} joint values in the last axis, got shape {q.shape}")
    subs = {str(k): v for k, v in {**model.defaults, **values}.items()}
    num = {}
    for i, r in enumerate(model.rows):
        for name in ("a", "d"):
            e = sp.sympify(getattr(r, name))
            missing = sorted(str(x) for x in e.free_symbols if str(x) not in subs)
            if missing:
                raise ModelError(f"values: give numbers for {missing} (DH row {i + 1}, {name})")
            num[i, name] = float(e.subs({x: subs[str(x)] for x in e.free_symbols}))
    return dh_chain([(r.kind == "R", num[i, "a"], float(r.cos_alpha), float(r.sin_alpha),
                      num[i, "d"], float(r.cos_theta), float(r.sin_theta))
                     for i, r in enumerate(model.rows)], q)


def dh_chain(rows: Sequence[tuple[bool, float, float, float, float, float, float]],
             q: NDArray[np.float64]) -> NDArray[np.float64]:
    """:math:`{}^0T_0 = I, {}^0T_1 = A_1, \\dots, {}^0T_n = A_1 \\cdots A_n`, ``(..., n + 1,
    4, 4)``, of a standard DH chain at ``q`` (..., n): :math:`A_i = R_z(\\theta_i)\\,T_z(d_i)
    \\,T_x(a_i)\\,R_x(\\alpha_i)` (Siciliano et al., *Robotics*, eq. 2.52), row ``i`` the
    numbers ``(revolute, a, cos α, sin α, d, cos θ, sin θ)``, :math:`q_i` added to
    :math:`\\theta_i` (as :math:`\\cos(q_i + \\theta_i) = \\cos q_i \\cos\\theta_i - \\sin q_i
    \\sin\\theta_i`) or to :math:`d_i`. One configuration (``q`` of one axis) is built from
    floats, a batch with array operations."""
    if q.shape[-1:] != (len(rows),):
        raise ModelError(f"q: expected {len(rows)} joint values in the last axis, got shape "
                         f"{q.shape}")
    batch = q.shape[:-1]
    cos, sin = (math.cos, math.sin) if not batch else (np.cos, np.sin)
    T = np.tile(np.eye(4), batch + (1, 1)) if batch else np.eye(4)
    out = [T]
    for (rev, a, ca, sa, d, ct0, st0), qi in zip(rows, q.tolist() if not batch else
                                                 np.moveaxis(q, -1, 0)):
        if rev:
            cq, sq = cos(qi), sin(qi)
            ct, st = cq * ct0 - sq * st0, sq * ct0 + cq * st0
        else:
            ct, st, d = ct0, st0, qi + d
        T = T @ _dh_matrix(ct, st, ca, sa, a, d, batch)
        out.append(T)
    return np.stack(out, -3)


def _dh_matrix(ct, st, ca, sa, a, d, batch: tuple[int, ...]) -> NDArray[np.float64]:
    """:math:`A_i` of :func:`dh_chain` from :math:`\\cos\\theta_i, \\sin\\theta_i` and the
    row's numbers: floats (``batch`` empty, one configuration) or arrays of shape ``batch``."""
    rows = ((ct, -st * ca, st * sa, a * ct), (st, ct * ca, -ct * sa, a * st), (0.0, sa, ca, d),
            (0.0, 0.0, 0.0, 1.0))
    if not batch:
        return np.array(rows)
    A = np.empty(batch + (4, 4))
    for r, row in enumerate(rows):
        for c, v in enumerate(row):
            A[..., r, c] = v
    return A


_SYMBOLIC: dict = {}


def _symbolic_of(meta: dict) -> Any:
    """The SymbolicModel a generated module was made from, when it is one of the catalog's
    robots or a :func:`~roboctrl.models.symbolic.planar` chain (same structural key);
    ``None`` otherwise."""
    key = meta.get("key")
    if key not in _SYMBOLIC:
        from .robots import CATALOG
        from .symbolic import derive_robot, planar

        name, n = str(meta.get("name", "")), len(meta.get("joint_types", ()))
        found = None
        for make in ((lambda: derive_robot(name)) if name in CATALOG else None,
                     lambda: planar(n), lambda: planar(n, gravity=False)):
            if make is None:
                continue
            try:
                sym = make()
            except (ValueError, TypeError):
                continue
            if sym.key == key:
                found = sym
                break
        _SYMBOLIC[key] = found
    return _SYMBOLIC[key]


def joint_frames(robot: Any, q: ArrayLike, **values: float) -> NDArray[np.float64]:
    """The frames of the chain of ``robot`` at ``q``, base first, end effector last,
    ``(..., m, 4, 4)`` (see the module's description for each kind of model)."""
    own = getattr(robot, "joint_frames", None)
    if callable(own):
        return np.asarray(own(q), dtype=float)
    if hasattr(robot, "rows") and hasattr(robot, "defaults"):  # a SymbolicModel
        return dh_frames(robot, q, **values)
    points = getattr(robot, "link_points", None)
    if callable(points):
        return _planar(np.asarray(points(q), dtype=float))
    meta = getattr(getattr(robot, "module", None), "META", None)
    if isinstance(meta, dict):  # a generated model: the DH table of its symbolic model
        sym = _symbolic_of(meta)
        if sym is not None:
            return dh_frames(sym, q, **{**robot.physical_parameters, **values})
    hint = ("; a generated model draws from its SymbolicModel (pass model=derive(...))"
            if hasattr(robot, "module") and hasattr(robot, "values") else "")
    raise ModelError(f"robot: expected a model with the frames of every link (joint_frames, "
                     f"link_points or a DH table), got {type(robot).__name__}{hint}")
