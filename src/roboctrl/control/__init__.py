"""Control laws, one module per family; every law follows :class:`Controller`'s protocol.

=====================  ==========================================================
module                 laws
=====================  ==========================================================
``regulation``         PD, PDGravityCancellation, PDGravityCompensation, PID (§8)
``learning``           IterativeLearning (§9)
``tracking``           FeedbackLinearization, PadenPanja (§10)
``adaptive``           SlotineLi (§12)
``cartesian``          CartesianFeedbackLinearization, TaskFrameControl (§13)
``interaction``        impedance, contact-force cancellation, hybrid (§15–16)
=====================  ==========================================================
"""

from .._lazy import lazy_exports
from .base import Controller, JointLaw
from .regulation import PD, PID, PDGravityCancellation, PDGravityCompensation

_LAZY = {
    "IterativeLearning": ".learning",
    "FeedbackLinearization": ".tracking",
    "PadenPanja": ".tracking",
    "SlotineLi": ".adaptive",
    "CartesianFeedbackLinearization": ".cartesian",
    "TaskFrameControl": ".cartesian",
    "ImpedanceControl": ".interaction",
    "PDContactForceCancellation": ".interaction",
    "HybridForceMotion": ".interaction",
}
# moved to the layers that run simulations; the modules' shims warn (DeprecationWarning)
_MOVED = {
    "run_iterative_learning": ".learning",
    "ILCResult": ".learning",
    "compare_laws": ".tracking",
    "ComparisonTable": ".tracking",
}
_lazy, __dir__ = lazy_exports(__name__, _LAZY)
_old, _ = lazy_exports(__name__, _MOVED)


def __getattr__(name):
    return _old(name) if name in _MOVED else _lazy(name)

__all__ = [
    "Controller",
    "JointLaw",
    "PD",
    "PDGravityCancellation",
    "PDGravityCompensation",
    "PID",
    *_LAZY,
]
