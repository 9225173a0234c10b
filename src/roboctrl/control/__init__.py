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

from .._deprecated import lazy_exports_with_moved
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
__getattr__, __dir__ = lazy_exports_with_moved(__name__, _LAZY, _MOVED)

__all__ = [
    "Controller",
    "JointLaw",
    "PD",
    "PDGravityCancellation",
    "PDGravityCompensation",
    "PID",
    *_LAZY,
]
