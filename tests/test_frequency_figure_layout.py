"""The tour's three-panel force-loop figure (§15): every title and label lies inside the
saved image (the Bode title, with the margins, was once cut at the left edge)."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")

from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402

from roboctrl.analysis import ForceLoop, mass_spring_plant  # noqa: E402
from roboctrl.analysis.force import pi_control  # noqa: E402
from roboctrl.plot.frequency import plot_force_frequency  # noqa: E402


def test_every_title_of_the_force_loop_figure_is_inside_the_image():
    loop = ForceLoop(mass_spring_plant(1, 100, 10), pi_control(4, "K_I"))
    fig = plot_force_frequency(loop, gain="K_I", K_I=20)
    canvas = FigureCanvasAgg(fig)
    fig.savefig(io.BytesIO(), format="png")  # laid out as report.document.figure_png does
    renderer = canvas.get_renderer()
    width, height = fig.bbox.width, fig.bbox.height
    texts = [ax.title for ax in fig.axes] + [ax.xaxis.label for ax in fig.axes] \
        + [ax.yaxis.label for ax in fig.axes]
    titled = [t for t in texts if t.get_text()]
    assert any("margin" in t.get_text() for t in titled)  # the Bode title is among them
    for t in titled:
        box = t.get_window_extent(renderer)
        assert box.x0 >= 0 and box.x1 <= width and box.y0 >= 0 and box.y1 <= height, \
            f"{t.get_text()!r} outside the {width:.0f}×{height:.0f} image: {box}"
