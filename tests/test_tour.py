"""The main job: `roboctrl tour` writes a self-contained report whose figures all decode."""

import base64
import html.parser
import io

import pytest
from PIL import Image

from roboctrl.cli.main import main


class _Images(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.srcs, self.sections = [], []
        self._in_h2 = False

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.srcs.append(dict(attrs)["src"])
        self._in_h2 = tag == "h2"

    def handle_data(self, data):
        if self._in_h2:
            self.sections.append(data)
            self._in_h2 = False


# The whole tour takes 100 CPU-s on a cold cache (mostly compiling each section's loops): it
# runs with the slow tests. make test runs a part of it through the same command (a GIF and
# figures, two law sections with their conditions tables, a summary); the other sections run
# in make test on their own: Models and §16 from forked workers
# (test_sections_from_forked_workers_...), §9 with spawned ones in make test-slow, §14 and
# §15 (tests/test_browser.py), the 3-D view (tests/test_animation_html.py), identification
# and the lab (tests/test_tour_identification.py, tests/test_tour_lab.py).
PART = ["Models", "§13", "§16"]


@pytest.fixture(scope="module")
def tour(tmp_path_factory):
    out = tmp_path_factory.mktemp("tour")
    status = main(["tour", "--out", str(out), "--quiet"])
    return status, out


@pytest.fixture(scope="module")
def tour_part(tmp_path_factory):
    out = tmp_path_factory.mktemp("tour-part")
    status = main(["tour", "--out", str(out), "--quiet", "--jobs", "1",
                   *(a for title in PART for a in ("--only", title))])
    return status, out


@pytest.mark.slow
def test_tour_runs_every_section(tour, capsys):
    status, out = tour
    assert status == 0
    text = (out / "report.md").read_text()
    for title in ("§8 Regulation", "§9 Iterative learning", "§10 Trajectory tracking",
                  "§12 Adaptive", "§13 Cartesian", "§14 Constrained", "§15 Force",
                  "§16 Hybrid", "§17 Visual servoing", "Summary"):
        assert title in text, title
    assert "FAILED" not in text


def test_part_of_the_tour_runs_its_sections_only(tour_part):
    status, out = tour_part
    assert status == 0
    text = (out / "report.md").read_text()
    for title in ("Models: the planar 2R", "§13 Cartesian", "§16 Hybrid", "Summary"):
        assert title in text, title
    assert "§8 Regulation" not in text and "§15 Force" not in text
    assert "FAILED" not in text


@pytest.mark.parametrize("which", ["tour_part", pytest.param("tour", marks=pytest.mark.slow)])
def test_report_html_is_self_contained_and_every_image_decodes(which, request):
    _, out = request.getfixturevalue(which)
    page = (out / "report.html").read_text()
    parser = _Images()
    parser.feed(page)
    assert len(parser.srcs) >= (15 if which == "tour" else 4)
    kinds = set()
    for src in parser.srcs:
        assert src.startswith("data:image/"), src[:40]
        head, b64 = src.split(",", 1)
        img = Image.open(io.BytesIO(base64.b64decode(b64)))
        img.load()
        assert img.size[0] > 50 and img.size[1] > 50
        kinds.add(img.format)
        if img.format == "GIF":
            assert img.n_frames > 5
    assert kinds == {"PNG", "GIF"}
    assert "http://" not in page and "https://" not in page  # nothing to fetch
    assert (out / "arm.gif").stat().st_size > 0


@pytest.mark.slow
def test_tour_on_the_ur5(tmp_path):
    assert main(["tour", "--robot", "ur5", "--out", str(tmp_path), "--quiet"]) == 0
    text = (tmp_path / "report.md").read_text()
    assert "FAILED" not in text
    assert "roboctrl tour — ur5" in text


@pytest.mark.parametrize("which", ["tour_part", pytest.param("tour", marks=pytest.mark.slow)])
def test_every_law_section_shows_its_conditions_table(which, request):
    """Each law section carries the law's equation, the conditions table and plots, and the
    impedance, hybrid and Slotine–Li rows of the summary their verdict."""
    _, out = request.getfixturevalue(which)
    full = which == "tour"
    sections = {}
    for block in (out / "report.md").read_text().split("\n## ")[1:]:
        title, _, body = block.partition("\n")
        sections[title] = body
    header = "| condition | statement | value | threshold | holds |"
    for key, laws in (("§8", 4), ("§10", 4), ("§12", 2), ("§13", 2), ("§15", 1), ("§16", 1)):
        if not (full or any(key == title.split()[0] for title in PART)):
            continue
        body = next(b for t, b in sections.items() if t.startswith(key))
        assert body.count(header) >= laws, key
        assert "$$" in body and "![" in body, key                # an equation and a figure
    summary = sections["Summary"]
    laws = ("impedance (wall)", "hybrid force/motion (wall)", "Slotine–Li (wrong model)")
    for law in laws if full else ("hybrid force/motion (wall)",):
        row = next(r for r in summary.splitlines() if f"| {law} |" in r)
        assert "| satisfied |" in row or "| not guaranteed |" in row, row


def test_learning_section_on_an_arm_without_gravity(tmp_path):
    """`roboctrl tour --robot 3r.urdf` (gravity normal to the plane, α = 0) failed §9 with
    K_P = 1.5 α = 0; the gain now also has a stiffness floor from the joint inertias."""
    from roboctrl.models import Planar2R
    from roboctrl.report.document import Report
    from roboctrl.report.tour import Context, section_learning

    report = Report("t")
    ctx = Context(Planar2R(g0=0.0), "flat", report, tmp_path)
    section_learning(ctx, report.section("§9"))
    row = ctx.rows[-1]
    assert row.law == "IterativeLearning" and row.final_error < 1e-6
    ctx = Context(Planar2R(), "2r", report, tmp_path)   # with gravity: λ_min(K_P) = 1.5 α
    section_learning(ctx, report.section("§9 again"))
    text = [b[1] for b in report.sections[-1].blocks if b[0] == "text"][0]
    assert "ρ = α/(γλ_min(K_P) − α) = 0.5000" in text      # α/(2 · 1.5α − α)


@pytest.mark.parametrize("which", ["tour_part", pytest.param("tour", marks=pytest.mark.slow)])
def test_markdown_tables_are_well_formed(which, request):
    """Each row of every table of report.md has its header's cell count (a | inside a
    cell or a header, such as |u| or |g + JᵀF|, must be escaped)."""
    import re

    from roboctrl.report.document import Table

    md = Table(["law", "peak |u|"], [["PD", "|x| = 1"]]).to_markdown().splitlines()
    _, out = request.getfixturevalue(which)
    header = None
    for number, line in enumerate((out / "report.md").read_text().splitlines() + md, 1):
        if not line.startswith("|"):
            header = None
            continue
        cells = len(re.split(r"(?<!\\)\|", line.strip()[1:-1]))
        header = cells if header is None else header
        assert cells == header, (number, line)


def _masked_sections(md):
    """The report's sections by title, wall times, worker counts and figure numbers
    masked."""
    import re

    md = re.sub(r"\d+\.\d+ s|\| [\d.e+-]+ \|$|\d+ workers?|fig\d+", "·", md, flags=re.M)
    return {block.partition("\n")[0]: block for block in md.split("\n## ")[1:]}


def test_sections_from_forked_workers_are_the_serial_ones(tour_part, tmp_path):
    """Two workers (forked from the fork server that imported tour_preload) send rendered
    sections: the report's Models and §16 sections are those of the serial run."""
    from roboctrl.report.tour import run_tour

    assert run_tour(tmp_path, only=["Models", "§16"], jobs=2, progress=False,
                    start_method="forkserver") == 0
    serial = _masked_sections((tour_part[1] / "report.md").read_text())
    forked = _masked_sections((tmp_path / "report.md").read_text())
    assert len(forked) == 3  # the summary, Models, §16
    for title, body in forked.items():
        if title != "Summary":
            assert body == serial[title], title


def test_a_section_that_fails_even_to_render_is_reported_with_its_message(tmp_path,
                                                                            monkeypatch):
    """A section that raises after adding a block that cannot be rendered (unbalanced
    LaTeX), with a message holding "<", "$" and Markdown: the tour reports it (exit 1), the
    section keeps its figure and shows the message escaped, the other sections run."""
    import matplotlib.pyplot as plt

    import roboctrl.report.tour as tour

    def broken(ctx, sec):
        fig, ax = plt.subplots()
        ax.plot([0, 1], [1, 0])
        sec.figure(fig, caption="kept")
        plt.close(fig)
        sec.text("unbalanced $x^$ maths")
        raise RuntimeError("bad <Planar2R object> at $x^$ with **stars**")

    monkeypatch.setattr(tour, "SECTIONS", [("Models: broken on purpose", broken),
                                           *tour.SECTIONS[1:]])
    assert tour.run_tour(tmp_path, only=["Models", "§16"], jobs=1, progress=False) == 1
    page = (tmp_path / "report.html").read_text()
    assert "This section FAILED: RuntimeError: bad &lt;Planar2R object&gt; at $x^$ with " \
           "**stars**" in page
    assert "alt='kept'" in page and "§16 Hybrid" in page
    md = (tmp_path / "report.md").read_text()
    assert "This section FAILED: RuntimeError: bad <Planar2R object>" in md


def test_a_start_method_that_does_not_exist_is_refused(tmp_path):
    from roboctrl.errors import ParameterError
    from roboctrl.report.tour import run_tour

    with pytest.raises(ParameterError, match="start_method: expected one of"):
        run_tour(tmp_path, start_method="threads", progress=False)


def test_the_workers_preload_imports():
    """The fork server's module imports (it would be skipped silently otherwise)."""
    import importlib

    mod = importlib.import_module("roboctrl.report.tour_preload")
    assert mod.cpu_target.target_context is not None


@pytest.mark.slow  # spawns worker processes
def test_sections_in_worker_processes_give_the_same_report(tmp_path):
    """`jobs=2` runs the sections in two spawned workers; the report is the serial one
    (same sections in the same order, same rows), wall times aside."""
    import re

    from roboctrl.errors import ParameterError
    from roboctrl.report.tour import run_tour

    texts = []
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}"
        assert run_tour(out, only=["Models", "§9"], jobs=jobs, progress=False) == 0
        md = (out / "report.md").read_text()
        texts.append(re.sub(r"\d+\.\d+ s|\| [\d.e+-]+ \|$|\d+ workers?", "·", md, flags=re.M))
    assert texts[0] == texts[1]
    assert "§9 Iterative learning" in texts[0] and "§8 Regulation" not in texts[0]
    with pytest.raises(ParameterError, match="only = .* matches no section"):
        run_tour(tmp_path / "x", only=["§99"], progress=False)
    with pytest.raises(ParameterError, match="jobs must be a positive integer"):
        run_tour(tmp_path / "x", jobs=0, progress=False)


def test_tour_command_line_only_and_jobs(tmp_path, capsys):
    """`roboctrl tour --only PREFIX --jobs N`: a prefix that matches nothing and a zero
    jobs count are bad input (exit 2, one line naming the option)."""
    assert main(["tour", "--out", str(tmp_path), "--quiet", "--only", "§99"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("roboctrl tour: error: --only: ['§99'] matches no section")
    assert err.count("\n") == 1
    assert main(["tour", "--out", str(tmp_path), "--quiet", "--jobs", "0"]) == 2
    assert capsys.readouterr().err == ("roboctrl tour: error: --jobs: expected a positive "
                                       "number of worker processes, got 0\n")
    assert main(["tour", "--out", str(tmp_path), "--quiet", "--only", "Models",
                 "--jobs", "1"]) == 0
    assert "Models: the planar 2R" in (tmp_path / "report.md").read_text()
