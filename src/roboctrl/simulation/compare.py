"""Several laws on one robot: tracking errors and peak torques side by side (formulary §10).

:func:`compare_laws` runs each law from one initial state with :func:`roboctrl.simulate`
and tabulates, per law, the RMS, final and maximum of the tracking-error norm
:math:`\\|e(t)\\| = \\|q_d(t) - q(t)\\|` and the peak torque :math:`\\max_t |u_i(t)|`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._optional import require
from .._validate import describe
from ..errors import ParameterError
from .core import simulate

if TYPE_CHECKING:
    import pandas

    from ..models.base import RobotModel
    from .result import SimulationResult

__all__ = ["compare_laws", "ComparisonTable"]


class ComparisonTable:
    """Rows of per-law figures from :func:`compare_laws`.

    Attributes
    ----------
    rows : list of dict
        One row per law: ``law``, ``rms_error``, ``final_error``, ``max_error``,
        ``peak_torque`` (max over joints) and ``peak_torque_i`` per joint.
    results : dict of str → SimulationResult
        The runs themselves, by law name.
    """

    COLUMNS = ("law", "rms_error", "final_error", "max_error", "peak_torque")

    def __init__(self, rows: list[dict[str, Any]], results: dict[str, SimulationResult]):
        self.rows = rows
        self.results = results

    def __len__(self):
        return len(self.rows)

    def __iter__(self):
        return iter(self.rows)

    def __getitem__(self, name):
        for row in self.rows:
            if row["law"] == name:
                return row
        raise KeyError(f"no law named {name!r}; laws are {[r['law'] for r in self.rows]}")

    def to_markdown(self, digits: int = 4) -> str:
        """A Markdown table with the columns of :attr:`COLUMNS`."""
        head = ["law", "RMS ‖e‖", "final ‖e‖", "max ‖e‖", "peak |u|"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in self.rows:
            cells = [str(r["law"])] + [f"{r[c]:.{digits}g}" for c in self.COLUMNS[1:]]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def to_dataframe(self) -> pandas.DataFrame:
        """The rows as a :class:`pandas.DataFrame` indexed by law."""
        pd = require("pandas", "ComparisonTable.to_dataframe")
        return pd.DataFrame(self.rows).set_index("law")

    def units(self) -> dict[str, str]:
        """The unit of each column (from the robot's joint types: rad or m, N·m or N)."""
        from .tables import joint_units

        robot = next((r.robot for r in self.results.values()), None)
        u = joint_units(robot)
        return {"law": "", "rms_error": u["position"], "final_error": u["position"],
                "max_error": u["position"], "peak_torque": u["torque"]}

    def _repr_html_(self) -> str:
        """The table with a unit in every numeric column header (notebooks)."""
        from .._display import html_table, number

        units = self.units()
        names = ("law", "RMS ‖e‖", "final ‖e‖", "max ‖e‖", "peak |u|")
        head = [n + (f" [{units[c]}]" if units[c] else "") for n, c in zip(names, self.COLUMNS)]
        rows = [[r["law"]] + [number(r[c]) for c in self.COLUMNS[1:]] for r in self.rows]
        return html_table(head, rows, title=f"{len(self.rows)} laws compared")

    def __repr__(self):
        return self.to_markdown()


def compare_laws(robot: RobotModel, laws: dict, t_final: float, q0: ArrayLike,
                 dq0: ArrayLike | None = None, **simulate_options: Any) -> ComparisonTable:
    """Run several laws on one robot from one initial state and tabulate how they track.

    Parameters
    ----------
    robot : RobotModel
        The simulated ("true") robot, shared by every run.
    laws : dict of str → Controller
        The laws by display name; each must track a joint reference (``law.reference``).
    t_final : float
        Duration of every run [s].
    q0, dq0 : array (n,)
        The common initial state (``dq0`` defaults to rest).
    **simulate_options
        Passed to :func:`roboctrl.simulate` (``dt``, ``method``, ``disturbance``, …).

    Returns
    -------
    ComparisonTable
        RMS, final and maximum tracking-error norms and peak torques, one row per law,
        and the runs in ``.results``.

    Examples
    --------
    >>> from roboctrl.control import FeedbackLinearization, PadenPanja
    >>> from roboctrl.models import Planar2R
    >>> from roboctrl.trajectory import Quintic
    >>> robot = Planar2R()
    >>> ref = Quintic([0.0, 0.0], [1.0, 0.5], T=1.0)
    >>> laws = {"FL": FeedbackLinearization(robot, 100.0, 20.0, ref),
    ...         "PP": PadenPanja(robot, 100.0, 20.0, ref)}
    >>> table = compare_laws(robot, laws, 1.0, q0=[0.0, 0.0], dt=5e-3)
    >>> [row["law"] for row in table], bool(table["FL"]["final_error"] < 1e-6)
    (['FL', 'PP'], True)
    """
    if not isinstance(laws, dict) or not laws:
        raise ParameterError(f"laws: expected a non-empty dict of name → law, got {describe(laws)}")
    rows, results = [], {}
    for name, law in laws.items():
        if getattr(law, "reference", None) is None:
            raise ParameterError(
                f"laws[{name!r}]: expected a law that tracks a reference (with a `reference` "
                f"attribute), got {type(law).__name__}"
            )
        res = simulate(robot, law, t_final, q0, dq0, **simulate_options)
        if res.e is None:
            raise ParameterError(
                f"laws[{name!r}]: its reference is not a joint reference of dimension "
                f"{robot.n}, so there is no joint tracking error to compare"
            )
        peak = res.peak_torque()
        row = {
            "law": str(name),
            "rms_error": float(np.max(res.rms_error())),
            "final_error": float(np.max(res.final_error())),
            "max_error": float(np.max(res.error_norm())),
            "peak_torque": float(np.max(peak)),
        }
        flat = np.max(peak.reshape(-1, peak.shape[-1]), axis=0)
        row.update({f"peak_torque_{i + 1}": float(v) for i, v in enumerate(flat)})
        rows.append(row)
        results[str(name)] = res
    return ComparisonTable(rows, results)
