"""Every python block of docs/formulary.md runs, in order, in one namespace."""

import pathlib
import re

DOC = pathlib.Path(__file__).parent.parent / "docs" / "formulary.md"


def test_formulary_examples_run(capsys):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) >= 12
    namespace: dict = {}
    for i, code in enumerate(blocks):
        exec(compile(code, f"{DOC.name}[block {i}]", "exec"), namespace)  # noqa: S102 - our own doc
