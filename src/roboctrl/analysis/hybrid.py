"""Hybrid force/motion task specification (formulary §16, corrections §16).

In the task frame of a frictionless rigid contact each of the six directions
(translations x, y, z and rotations about them) is either

- **velocity-controlled** (free motion, :math:`K` of them): natural constraint
  :math:`f_i = 0` (or :math:`m_i = 0`), artificial constraint :math:`v_i = v_{i,d}`
  (:math:`\\omega_i = \\omega_{i,d}`);
- **force-controlled** (the environment reacts, :math:`6 - K` of them): natural constraint
  :math:`v_i = 0` (:math:`\\omega_i = 0`), artificial constraint :math:`f_i = f_{i,d}`
  (:math:`m_i = m_{i,d}`).

(The formulary's step 3 swaps the roles of :math:`K` and :math:`6 - K`, and writes
:math:`\\varpi` for :math:`\\omega`.) The selection matrices :math:`S_v` (6×K) and
:math:`S_f` (6×(6−K)) pick the two subspaces: twist :math:`= S_v\\,\\nu`, wrench
:math:`= S_f\\,\\phi`, with :math:`S_v^TS_f = 0`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ParameterError

__all__ = ["HybridTaskSpec", "DIRECTIONS"]

#: the six task-frame directions: translations and rotations about the axes
DIRECTIONS = ("x", "y", "z", "rx", "ry", "rz")
_PLANAR = ("x", "y", "rz")


class HybridTaskSpec:
    """Which task-frame directions are velocity- and which force-controlled (§16).

    Parameters
    ----------
    velocity : sequence of str
        The free-motion directions, among ``"x", "y", "z", "rx", "ry", "rz"``
        (``"x", "y", "rz"`` when ``planar``). Their number is :math:`K`.
    planar : bool
        A planar task (3 directions: x, y and the rotation about z) instead of 6.
    desired : dict, optional
        Desired values for the artificial constraints by direction (velocities for the
        velocity-controlled directions, forces/torques for the others; default symbolic).

    Examples
    --------
    A peg sliding on a table (z the table normal):

    >>> spec = HybridTaskSpec(velocity=["x", "y", "rz"])
    >>> spec.K, spec.force_directions
    (3, ('z', 'rx', 'ry'))
    >>> print(spec.table().splitlines()[2])
    | x | $f_x = 0$ | $v_x = v_{x,d}$ |
    """

    def __init__(self, velocity: Any, *, planar: bool = False, desired: Any = None):
        dirs = _PLANAR if planar else DIRECTIONS
        if isinstance(velocity, str):
            raise ParameterError(f"velocity: expected a sequence of direction names among "
                                 f"{dirs}, e.g. ['x', 'y'], got the string {velocity!r}")
        velocity = tuple(velocity)
        bad = [d for d in velocity if d not in dirs]
        if bad or len(set(velocity)) != len(velocity):
            raise ParameterError(f"velocity: expected distinct directions among {dirs}, got "
                                 f"{list(velocity)}")
        self.directions = dirs
        self.velocity_directions = tuple(d for d in dirs if d in velocity)
        self.force_directions = tuple(d for d in dirs if d not in velocity)
        self.planar = bool(planar)
        desired = dict(desired or {})
        unknown = set(desired) - set(dirs)
        if unknown:
            raise ParameterError(f"desired: unknown direction(s) {sorted(unknown)}; expected "
                                 f"some of {dirs}")
        for d, val in desired.items():
            if isinstance(val, bool) or not isinstance(val, int | float) or not np.isfinite(val):
                raise ParameterError(f"desired[{d!r}]: expected a finite number, got {val!r}")
        self.desired = desired

    @property
    def K(self) -> int:
        """Number of velocity-controlled (free-motion) directions."""
        return len(self.velocity_directions)

    @property
    def n_force(self) -> int:
        """Number of force-controlled directions, :math:`6 - K` (:math:`3 - K` planar)."""
        return len(self.force_directions)

    def selection_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """:math:`(S_v, S_f)`: columns of the identity spanning the two subspaces."""
        eye = np.eye(len(self.directions))
        iv = [self.directions.index(d) for d in self.velocity_directions]
        jf = [self.directions.index(d) for d in self.force_directions]
        return eye[:, iv], eye[:, jf]

    @staticmethod
    def _names(d):
        rot = d.startswith("r")
        ax = d[-1]
        return (rf"\omega_{ax}" if rot else f"v_{ax}", f"m_{ax}" if rot else f"f_{ax}", ax)

    def constraints(self) -> list[tuple[str, str, str]]:
        """``(direction, natural, artificial)`` per direction, in LaTeX."""
        rows = []
        for d in self.directions:
            vel, force, ax = self._names(d)
            want = self.desired.get(d)
            if d in self.velocity_directions:
                target = f"{want:g}" if want is not None else f"{vel.split('_')[0]}_{{{ax},d}}"
                rows.append((d, f"{force} = 0", f"{vel} = {target}"))
            else:
                target = f"{want:g}" if want is not None else f"{force.split('_')[0]}_{{{ax},d}}"
                rows.append((d, f"{vel} = 0", f"{force} = {target}"))
        return rows

    def table(self) -> str:
        """The natural/artificial constraint table in Markdown."""
        lines = ["| direction | natural constraint | artificial constraint |", "|---|---|---|"]
        lines += [f"| {d} | ${nat}$ | ${art}$ |" for d, nat, art in self.constraints()]
        return "\n".join(lines)

    def __repr__(self):
        return (f"HybridTaskSpec(velocity={list(self.velocity_directions)}, "
                f"force={list(self.force_directions)}, K={self.K})")
