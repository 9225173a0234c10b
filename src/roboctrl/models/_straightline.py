"""Compile generated straight-line scalar functions to machine code, directly through LLVM.

numba's front end types and lowers a function statement by statement, at about a
millisecond per arithmetic operation: a generated rigid-body kernel of a few thousand
operations would take tens of seconds to compile. The generated functions use a small
subset of Python —

- assignments ``t = <expr>`` and stores ``out[i] = <expr>``, ``out[i, j] = <expr>``;
- ``+ - *`` on floats, unary ``-``, float constants, items ``a[k]`` of the array arguments;
- ``math.sin``, ``math.cos``, ``math.floor``, ``abs``;
- conditional expressions ``x if <a> == <b> else y`` (also ``<``, ``>``), evaluated lazily;
- a final ``return`` (ignored) —

which :func:`compile_function` translates to LLVM IR itself, inside a numba intrinsic. The
jitted wrapper compiles in a fraction of a second, is callable from Python and from other
jitted code, and performs the same IEEE operations in the same order as the Python text (no
reassociation, no contraction into fused multiply–adds), so its results equal the
interpreted function's bit for bit. With ``contract=True`` each ``+ - *`` carries LLVM's
``contract`` fast-math flag and nothing else: LLVM may fuse a product and the sum or
difference it feeds into one fused multiply–add (one rounding where the text has two, so
results then differ from the interpreted ones at the rounding level), still without
reassociation, and with NaN and infinity propagated as IEEE prescribes (a loop's NaN checks
still see them). A function of a generated module (a file) can be
cached on disk under a key that names its text and this translator: it is then named after
that module (its machine-code symbol and its cache entry), and another process loads it
without parsing or translating anything.
"""

from __future__ import annotations

import ast
import functools
import re
from collections.abc import Callable
from typing import Any

__all__ = ["compile_function"]


def compile_function(source: str, name: str, *, module: Any = None, key: str = "",
                     contract: bool = False) -> Any:
    """The jitted form of the function ``name`` defined in ``source`` (module notes).

    Its arguments are arrays (float64, any layout); it returns nothing. With the
    generated ``module`` whose file holds ``source``, and a ``key`` naming that text and
    this translator (a change of either must change it), the compiled function is cached
    on disk (:func:`roboctrl._cache.keyed_function_cache`, entries named after the module
    and ``name``): another process loads it instead of translating again. Otherwise it has
    a name of its own in this process, and is compiled into, and cached with, the loop
    that calls it. ``contract`` allows fused multiply–adds (module notes; it is part of
    the cache entry's key).

    >>> import numpy as np
    >>> src = "def k_f(x, out):\\n    t0 = x[0] * x[1]\\n    out[0] = t0 - 1.0\\n"
    >>> f = compile_function(src, "k_f")
    >>> out = np.zeros(1)
    >>> f(np.array([3.0, 2.0]), out)
    >>> out
    array([5.])
    """
    from ..kernel import jit

    head = re.search(rf"^def {re.escape(name)}\(([^)]*)\):", source, re.MULTILINE)
    if head is None:
        raise ValueError(f"name: no function {name!r} in the source")
    params = tuple(a.strip() for a in head.group(1).split(","))
    args = ", ".join(f"a{i}" for i in range(len(params)))
    path = getattr(module, "__file__", "") or ""
    if module is not None and not key:
        raise ValueError("key: a function cached with its module needs a key")
    # a cached function is named after the generated module and placed at its line there
    # (its symbol and its cache entry); another one gets a unique name when jitted
    line = source.count("\n", 0, head.start())
    scope: dict[str, Any] = {"body": _intrinsic(source, name, params, contract),
                             "__name__": module.__name__ if path else __name__}
    pad = "\n" * line if path else ""
    text = f"{pad}def {name}({args}):\n    body({args})\n"
    exec(compile(text, path or "<generated>", "exec"), scope)
    fn = scope[name]
    if not path:
        return jit(fn, cache=False)
    from .._cache import keyed_function_cache

    disp = jit(fn, cache=True)  # numba's cache keys by the file: keyed by ``key`` instead
    disk = keyed_function_cache(fn, key + ("+contract" if contract else ""))
    if disk is not None:
        disp._cache = disk
    return disp


@functools.lru_cache(maxsize=8)
def _functions(source: str) -> dict[str, ast.FunctionDef]:
    """The functions of ``source``, parsed once (when the first of them is compiled)."""
    return {f.name: f for f in ast.parse(source).body if isinstance(f, ast.FunctionDef)}


def _intrinsic(source: str, name: str, params: tuple[str, ...], contract: bool) -> Callable:
    from numba.core import types
    from numba.extending import intrinsic

    def typer(typingctx, *tys):
        body = _functions(source)[name].body
        return types.none(*tys), lambda context, builder, sig, args: _lower(
            params, body, context, builder, sig, args, contract)

    # numba reads the arguments of an intrinsic from its signature: spell them out
    args = ", ".join(f"a{i}" for i in range(len(params)))
    scope: dict[str, Any] = {"typer": typer}
    exec(f"def run(typingctx, {args}):\n    return typer(typingctx, {args})\n", scope)
    return intrinsic(scope["run"])


_FCMP = {ast.Eq: "==", ast.Lt: "<", ast.Gt: ">", ast.LtE: "<=", ast.GtE: ">="}
_MATH = {"sin": "llvm.sin", "cos": "llvm.cos", "floor": "llvm.floor"}


def _lower(params, body, context, builder, sig, args, contract=False):
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.np.arrayobj import make_array

    dbl = ir.DoubleType()
    arrays = {p: (ty, make_array(ty)(context, builder, v))
              for p, ty, v in zip(params, sig.args, args)}
    env: dict[str, Any] = {}
    flags = ("contract",) if contract else ()

    def pointer(node):
        name = node.value.id
        idx = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
        ty, ary = arrays[name]
        inds = [context.get_constant(types.intp, int(i.value)) for i in idx]
        return cgutils.get_item_pointer(context, builder, ty, ary, inds)

    def intrinsic(name, x):
        return builder.call(builder.module.declare_intrinsic(name, [dbl]), [x])

    def value(node):
        if isinstance(node, ast.BinOp):
            a, b = value(node.left), value(node.right)
            op = {ast.Add: builder.fadd, ast.Sub: builder.fsub, ast.Mult: builder.fmul}
            return op[type(node.op)](a, b, flags=flags)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return builder.fneg(value(node.operand))
        if isinstance(node, ast.Constant):
            return ir.Constant(dbl, float(node.value))
        if isinstance(node, ast.Name):
            return env[node.id]
        if isinstance(node, ast.Subscript):
            return builder.load(pointer(node))
        if isinstance(node, ast.Call):
            (arg,) = node.args
            if isinstance(node.func, ast.Name) and node.func.id == "abs":
                return intrinsic("llvm.fabs", value(arg))
            return intrinsic(_MATH[node.func.attr], value(arg))
        if isinstance(node, ast.IfExp):
            test = node.test
            cond = builder.fcmp_ordered(_FCMP[type(test.ops[0])], value(test.left),
                                        value(test.comparators[0]))
            with builder.if_else(cond) as (then, otherwise):
                with then:
                    yes, yes_block = value(node.body), builder.block
                with otherwise:
                    no, no_block = value(node.orelse), builder.block
            phi = builder.phi(dbl)
            phi.add_incoming(yes, yes_block)
            phi.add_incoming(no, no_block)
            return phi
        raise NotImplementedError(f"generated code: unsupported {ast.dump(node)[:80]}")

    for stmt in body:
        if isinstance(stmt, ast.Return):
            break
        (target,) = stmt.targets
        if isinstance(target, ast.Name):
            env[target.id] = value(stmt.value)
        else:
            builder.store(value(stmt.value), pointer(target))
    return context.get_dummy_value()
