"""The command line: ``roboctrl tour``, ``simulate``, ``check``, ``derive``, ``analyse-force``, ``sweep``.

:mod:`.main` parses the arguments (``main``, ``build_parser``); :mod:`.commands` holds
one function per subcommand.
"""

from .._lazy import lazy_exports

_SUBMODULES = ("main", "commands")
__getattr__, __dir__ = lazy_exports(__name__, {}, _SUBMODULES)

__all__ = [*_SUBMODULES]
