"""Analyses: stability conditions, bounds, equilibria, Laplace-domain loops, exercise tools."""

from .._lazy import lazy_exports

_LAZY = {
    # regulation (§8–9)
    "gravity_gradient_bound": ".regulation",
    "GravityBound": ".regulation",
    "check_regulation": ".regulation",
    "ConditionReport": ".regulation",
    "pd_equilibrium": ".regulation",
}
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

__all__ = [*_LAZY]
