"""arm_gif: one member of a batch is drawn as its own run would be; arguments are checked."""

import io

import numpy as np
import pytest
from PIL import Image, ImageSequence

from roboctrl import simulate
from roboctrl.control import PD
from roboctrl.errors import ParameterError
from roboctrl.models import Planar2R
from roboctrl.plot.animation import _palette_frames, arm_gif


def _frames(data: bytes):
    img = Image.open(io.BytesIO(data))
    return [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(img)]


@pytest.fixture(scope="module")
def runs():
    robot = Planar2R()
    kps = np.array([10.0, 60.0])
    batch = simulate(robot, PD(kps[:, None, None] * np.eye(2), 5.0, [0.8, 0.4]), 0.4,
                     [0.0, 0.0], dt=5e-3, backend="numpy")
    single = simulate(robot, PD(60.0, 5.0, [0.8, 0.4]), 0.4, [0.0, 0.0], dt=5e-3,
                      backend="numpy")
    return batch, single


def test_member_of_a_batch_draws_that_member(runs):
    batch, single = runs
    assert batch.q.shape[1] == 2
    a, b = _frames(arm_gif(batch, member=1, frames=5)), _frames(arm_gif(single, frames=5))
    assert len(a) == len(b) == 5
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    other = _frames(arm_gif(batch, member=0, frames=5))
    assert not np.array_equal(other[-1], a[-1])  # the soft gain lags: another picture


@pytest.mark.parametrize("kw, match", [
    (dict(member=2), r"member: expected the index of one run of the batch \(2,\)"),
    (dict(member="x"), r"member: expected the index"),
    (dict(), r"member: expected the index"),               # a batch needs a member
    (dict(member=0, frames=0), r"frames: expected a positive integer, got 0"),
    (dict(member=0, frames=2.5), r"frames: expected a positive integer, got 2.5"),
    (dict(member=0, duration_ms=-5), r"duration_ms: expected a positive number"),
])
def test_bad_arguments_are_named(runs, kw, match):
    """member=2 was a bare IndexError, frames=0 an IndexError after drawing nothing."""
    with pytest.raises(ParameterError, match=match):
        arm_gif(runs[0], **kw)


def test_each_frame_is_the_full_drawing_of_that_instant():
    """The planar frames are drawn over a copy of the still parts (blitting): each is the
    picture a fresh figure drawn in full at that instant gives, pixel for pixel (the path
    so far, the reference path and the arm, in that order)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from roboctrl.control import FeedbackLinearization
    from roboctrl.trajectory import Quintic

    robot, frames = Planar2R(), 4
    run = simulate(robot, FeedbackLinearization(robot, 50.0, 10.0, Quintic([0.0, 0.0], [1.0, 0.5],
                                                                         T=0.5)),
                   0.5, [0.3, 0.0], dt=5e-3)
    got = _frames(arm_gif(run, frames=frames))
    idx = np.linspace(0, len(run.t) - 1, frames).round().astype(int)
    wanted = []
    pts, goal = robot.link_points(run.q), robot.link_points(run.q_d)[:, -1]
    reach = float(np.abs(pts).max()) * 1.1 + 1e-9
    for i in idx:
        fig = Figure(figsize=(5.0, 5.0), dpi=96)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0.14, 0.11, 0.82, 0.80))
        ax.set(xlim=(-reach, reach), ylim=(-reach, reach), aspect="equal", xlabel="x [m]",
               ylabel="y [m]")
        ax.grid(True, alpha=0.3)
        ax.plot(pts[: i + 1, -1, 0], pts[: i + 1, -1, 1], color="tab:blue", lw=0.8, alpha=0.6)
        ax.plot(goal[:, 0], goal[:, 1], "--", color="0.5", lw=0.8)
        ax.plot(pts[i, :, 0], pts[i, :, 1], "-o", color="tab:orange", lw=3, ms=5)
        ax.set_title(f"t = {run.t[i]:.2f} s", fontsize=10)
        canvas.draw()
        rgba = np.ascontiguousarray(canvas.buffer_rgba())
        wanted.append((rgba.view("<u4")[..., 0] & 0xFFFFFF, rgba.shape[1::-1]))
    for k, want in enumerate(_palette_frames(wanted)):  # the same palette, so exactly
        assert np.array_equal(got[k], np.asarray(want.convert("RGB"))), k
        # and the palette barely departs from the drawing: the background and the lines
        # exact, a few antialiased edge pixels on their nearest colour
        packed = wanted[k][0]
        drawn = np.stack([packed & 255, (packed >> 8) & 255, packed >> 16], -1)
        assert np.array_equal(got[k][0, 0], [255, 255, 255])
        assert (got[k] == drawn).all(-1).mean() > 0.99, k


def test_frames_share_one_palette_exact_for_the_commonest_colours():
    """The 255 commonest colours of the first, middle and last frames are kept exactly;
    any other pixel (also one of a colour seen only in another frame) takes the palette
    colour nearest to it."""
    rng = np.random.default_rng(3)
    colours = rng.choice(1 << 24, size=320, replace=False).astype(np.uint32)
    counts = np.arange(320, 0, -1) + 10  # colour j is the j-th commonest
    base = np.repeat(colours, counts)
    frames = []
    for k in range(5):
        pixels = rng.permutation(base)
        if k == 1:  # a frame outside the sample, with a colour of its own
            pixels[:7] = 0x123456
        frames.append((pixels.reshape(1, -1), (pixels.size, 1)))
    images = _palette_frames(frames)
    palette = np.array(images[0].getpalette()[: 3 * 255]).reshape(-1, 3)
    unpack = lambda x: np.stack([x & 255, (x >> 8) & 255, x >> 16], -1).astype(int)
    assert {tuple(c) for c in palette} == {tuple(c) for c in unpack(colours[:255])}
    for (packed, _), im in zip(frames, images):
        assert im.getpalette()[: 3 * 255] == images[0].getpalette()[: 3 * 255]
        got = palette[np.asarray(im).ravel()]
        true = unpack(packed.ravel())
        seen, where = np.unique(packed.ravel(), return_inverse=True)
        nearest = palette[((unpack(seen)[:, None, :] - palette[None]) ** 2).sum(-1).argmin(1)]
        assert np.array_equal(got, nearest[where.ravel()])
        kept = np.isin(packed.ravel(), colours[:255])
        assert kept.mean() > 0.5 and np.array_equal(got[kept], true[kept])
