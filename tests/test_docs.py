"""Every python block of docs/formulary.md runs, in order, in one namespace; so do the
guide pages' (PAGES), each in its own."""

import pathlib
import re

import pytest

DOC = pathlib.Path(__file__).parent.parent / "docs" / "formulary.md"
# the guide pages whose python blocks run too, each page in its own namespace
PAGES = ("lab.md", "identification.md", "views.md")


def test_formulary_examples_run(capsys):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) >= 12
    namespace: dict = {}
    for i, code in enumerate(blocks):
        exec(compile(code, f"{DOC.name}[block {i}]", "exec"), namespace)  # noqa: S102 - our own doc


@pytest.mark.parametrize("name", PAGES)
def test_guide_examples_run(name):
    page = DOC.parent / name
    blocks = re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)
    assert blocks, f"docs/{name} has no python block"
    namespace: dict = {}
    for i, code in enumerate(blocks):
        exec(compile(code, f"{name}[block {i}]", "exec"), namespace)  # noqa: S102 - our own doc


def test_guide_pages_are_in_the_navigation():
    index = (DOC.parent / "index.md").read_text()
    for name in PAGES:
        assert f"\n{name.removesuffix('.md')}\n" in index, f"docs/index.md: no toctree entry for {name}"


def test_every_page_with_python_blocks_is_run():
    """A new page's examples run too: its python blocks are run here (PAGES), as the
    formulary's, or by tests/test_extending.py (extending.md)."""
    covered = {"formulary.md", "extending.md", *PAGES}
    pages = {p.name for p in DOC.parent.glob("*.md") if "```python" in p.read_text()}
    assert pages <= covered, f"docs pages whose python blocks no test runs: {sorted(pages - covered)}"


def test_readme_example_runs():
    readme = DOC.parent.parent / "README.md"
    blocks = re.findall(r"```python\n(.*?)```", readme.read_text(), flags=re.S)
    assert blocks
    for i, code in enumerate(blocks):
        exec(compile(code, f"README.md[block {i}]", "exec"), {})  # noqa: S102 - our own doc


def test_formulary_tables_are_well_formed():
    """Every row of a Markdown table has as many cells as its header (an unescaped | in a
    formula such as |g + JᵀF| ≤ τ_max split its row into extra columns)."""
    header = None
    for number, line in enumerate(DOC.read_text().splitlines(), 1):
        if not line.startswith("|"):
            header = None
            continue
        cells = len(re.split(r"(?<!\\)\|", line.strip()[1:-1]))
        if header is None:
            header = cells
        assert cells == header, f"docs/formulary.md:{number}: {cells} cells, header {header}"
