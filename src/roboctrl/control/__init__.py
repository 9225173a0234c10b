"""Control laws, one module per family; every law follows :class:`Controller`'s protocol.

=====================  ==========================================================
module                 laws
=====================  ==========================================================
``regulation``         PD, PDGravityCancellation, PDGravityCompensation, PID (§8)
``learning``           IterativeLearning, run_iterative_learning (§9)
``tracking``           FeedbackLinearization, PadenPanja, compare_laws (§10)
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
    "run_iterative_learning": ".learning",
    "ILCResult": ".learning",
    "FeedbackLinearization": ".tracking",
    "PadenPanja": ".tracking",
    "compare_laws": ".tracking",
    "ComparisonTable": ".tracking",
    "SlotineLi": ".adaptive",
    "CartesianFeedbackLinearization": ".cartesian",
    "TaskFrameControl": ".cartesian",
    "ImpedanceControl": ".interaction",
    "PDContactForceCancellation": ".interaction",
    "HybridForceMotion": ".interaction",
}
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

__all__ = [
    "Controller",
    "JointLaw",
    "PD",
    "PDGravityCancellation",
    "PDGravityCompensation",
    "PID",
    *_LAZY,
]
