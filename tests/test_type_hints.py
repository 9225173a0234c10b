"""Every public function and method carries type hints (issue 18, "the public surface").

Parsed with ``ast``: a public name (no leading underscore) defined at module level, or a
public method of a public class, annotates each parameter (``self``/``cls`` and ``*``-only
markers aside) and its return (``__init__`` aside). Nested functions (kernel closures built
by factories) are not public.
"""

import ast
import pathlib

import pytest

SRC = pathlib.Path(__file__).resolve().parent.parent / "src" / "roboctrl"


def _missing(fn: ast.FunctionDef, method: bool) -> list[str]:
    args = fn.args
    params = [*args.posonlyargs, *args.args, *args.kwonlyargs]
    if method and params and params[0].arg in ("self", "cls"):
        params = params[1:]
    if args.vararg is not None:
        params.append(args.vararg)
    if args.kwarg is not None:
        params.append(args.kwarg)
    out = [p.arg for p in params if p.annotation is None]
    if fn.returns is None and fn.name != "__init__":
        out.append("return")
    return out


def _public_defs(tree: ast.Module):
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not node.name.startswith("_"):
            yield node.name, node, False
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)) and (
                        not item.name.startswith("_") or item.name == "__init__"):
                    yield f"{node.name}.{item.name}", item, True


def _modules():
    for path in sorted(SRC.rglob("*.py")):
        yield pytest.param(path, id=str(path.relative_to(SRC)))


@pytest.mark.parametrize("path", list(_modules()))
def test_public_signatures_are_annotated(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    bad = {name: miss for name, fn, method in _public_defs(tree)
           if (miss := _missing(fn, method))}
    assert not bad, f"{path.relative_to(SRC)}: unannotated {bad}"
