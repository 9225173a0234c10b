"""Reports: the tour (HTML and Markdown, figures embedded) and worked solutions."""

from .._lazy import lazy_exports

_LAZY = {
    "Report": ".document",
    "Section": ".document",
    "Table": ".document",
    "figure_png": ".document",
    "run_tour": ".tour",
    "SECTIONS": ".tour",
    "Row": ".tour",
    "tour_section": ".vision",
}
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

__all__ = [*_LAZY]
