"""What every worker of the tour needs before its first section, done once.

Under ``roboctrl tour`` on Linux (``run_tour(start_method="forkserver")``) the tour's
worker processes are forked from a fork server that imports this module first: the
libraries every worker needs are imported, and numba's compiler set up, in the server, and
each worker starts with them instead of doing the same work again. python-control, which
one section needs, is left to the worker that runs it (with SciPy's signal and stats
modules, which it imports). Everything here is an optimisation: a worker without it does
the same work itself.
"""

# All of it guarded: the fork server forgives only an ImportError of this module (any
# other exception would stop it, and every tour worker with it).
try:
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import scipy.optimize  # noqa: F401
    import sympy  # noqa: F401

    from .. import analysis, control, plot, simulation  # noqa: F401
    from ..models import symbolic  # noqa: F401
    from . import tour  # noqa: F401
except Exception:  # pragma: no cover - the workers import what they need themselves
    pass

# numba's typing and target registries and its code generator, which the first compiled
# call of a process builds (0.4 s; a cached loop then loads in milliseconds). numba's own
# objects, not its documented API: should they change, the workers build them themselves.
try:
    from numba.core.registry import cpu_target

    cpu_target.typing_context.refresh()
    cpu_target.target_context.refresh()
    cpu_target.target_context.codegen()
except Exception:  # pragma: no cover - a numba without these objects
    cpu_target = None
