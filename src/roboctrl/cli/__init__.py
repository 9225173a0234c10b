"""The command line: ``roboctrl tour``, ``simulate``, ``check``, ``derive``, ``analyse-force``, ``sweep``."""
