"""Analyses: stability conditions, bounds, equilibria, Laplace-domain loops, exercise tools."""

from .._deprecated import lazy_exports_with_moved

_LAZY = {
    # regulation (§8–9)
    "gravity_gradient_bound": ".gravity",
    "GravityBound": ".gravity",
    "check_regulation": ".regulation",
    "ConditionReport": ".regulation",
    "pd_equilibrium": ".equilibrium",
    "PDEquilibrium": ".equilibrium",
    "Condition": ".regulation",
    "closed_loop_jacobian": ".equilibrium",
    "run_iterative_learning": ".learning",
    "ILCResult": ".learning",
    # environment interaction (§14–16)
    "Constraint": ".constrained",
    "constrained_dynamics": ".constrained",
    "ReducedDynamics": ".constrained",
    "ReducedStep": ".constrained",
    "simulate_reduced": ".constrained",
    "SymbolicReducedDynamics": ".constrained",
    "planar2r_symbolic": ".constrained",
    "ForceLoop": ".force",
    "mass_spring_plant": ".force",
    "two_mass_plant": ".force",
    "routh_array": ".force",
    "routh_hurwitz_conditions": ".force",
    "HybridTaskSpec": ".hybrid",
    "check_conditions": ".conditions",
    # worked-exercise tools
    "time_scaling": ".exercises",
    "TimeScaling": ".exercises",
    "max_contact_force": ".exercises",
    "ContactForce": ".exercises",
    "rest_to_rest_duration": ".exercises",
    "lyapunov_along": ".exercises",
    "LyapunovTrace": ".exercises",
    # redundancy (§13, exercises with null space)
    "pseudo_inverse": ".redundancy",
    "null_space_projector": ".redundancy",
    "damped_least_squares": ".redundancy",
    "manipulability": ".redundancy",
    "task_priority_velocity": ".redundancy",
    "task_priority_acceleration": ".redundancy",
    "TaskPriorityResult": ".redundancy",
    "solve_redundancy": ".redundancy",
}
# moved to roboctrl.scenario (files are read there); the module's shim warns
_MOVED = {"redundancy_file": ".redundancy"}
__getattr__, __dir__ = lazy_exports_with_moved(__name__, _LAZY, _MOVED)

__all__ = [*_LAZY]
