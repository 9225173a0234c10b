"""The compiled fast path: a fused numba loop of robot, law, reference and integrator.

:func:`plan` inspects the parts of a closed loop and returns a :class:`Plan`. When every
part has a compiled kernel the plan runs the whole loop in machine code; otherwise
``plan.ok`` is False and ``plan.reason`` says which part has none, and
:func:`roboctrl.simulate` falls back to the numpy path.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Plan", "plan"]


@dataclass(frozen=True)
class Plan:
    ok: bool
    reason: str = ""
    runner: object = None

    def run(self, x0, t_final, dt, **opts):
        return self.runner(x0, t_final, dt, **opts)


def plan(robot, controller, *, disturbance=None, environment=None, method="rk4") -> Plan:
    """Decide whether this closed loop can run compiled, and prepare the runner."""
    return Plan(False, "the compiled backend has no kernels yet")
