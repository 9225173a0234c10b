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

The generated kernels take the sine and cosine of a joint angle from one range reduction
and two polynomials in that subset (:func:`sincos_text`), within an ulp of libm for
|x| ≤ 1e5 and in about half the time of its call: a generator writes those lines itself
(the URDF kernels, whose interpreted text then computes what the compiled code does), or
leaves ``math.sin``, ``math.cos`` in its text for the translator to compile so
(``sincos=True``, the symbolic kernels: their interpreted text calls libm and stays fast
in Python). :func:`sincos` runs the same operations in Python.
"""

from __future__ import annotations

import ast
import functools
import math
import re
from collections.abc import Callable
from typing import Any

__all__ = ["compile_function", "sincos", "sincos_text", "SINCOS_NAMES"]


def compile_function(source: str, name: str, *, module: Any = None, key: str = "",
                     contract: bool = False, sincos: bool = False) -> Any:
    """The jitted form of the function ``name`` defined in ``source`` (module notes).

    Its arguments are arrays (float64, any layout); it returns nothing. With the
    generated ``module`` whose file holds ``source``, and a ``key`` naming that text and
    this translator (a change of either must change it), the compiled function is cached
    on disk (:func:`roboctrl._cache.keyed_function_cache`, entries named after the module
    and ``name``): another process loads it instead of translating again. Otherwise it has
    a name of its own in this process, and is compiled into, and cached with, the loop
    that calls it. ``contract`` allows fused multiply–adds (module notes; it is part of
    the cache entry's key). With ``sincos`` each ``math.sin(x)`` and ``math.cos(x)`` is
    compiled as the polynomial form of :func:`sincos` (one range reduction per argument,
    shared by its sine and cosine; libm beyond |x| = 1e5), within an ulp of the libm
    call the interpreted text makes (also part of the key).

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
    scope: dict[str, Any] = {"body": _intrinsic(source, name, params, contract, sincos),
                             "__name__": module.__name__ if path else __name__}
    pad = "\n" * line if path else ""
    text = f"{pad}def {name}({args}):\n    body({args})\n"
    exec(compile(text, path or "<generated>", "exec"), scope)
    fn = scope[name]
    if not path:
        return jit(fn, cache=False)
    from .._cache import keyed_function_cache

    disp = jit(fn, cache=True)  # numba's cache keys by the file: keyed by ``key`` instead
    disk = keyed_function_cache(fn, key + ("+contract" if contract else "")
                                + ("+sincos" if sincos else ""))
    if disk is not None:
        disp._cache = disk
    return disp


@functools.lru_cache(maxsize=8)
def _functions(source: str) -> dict[str, ast.FunctionDef]:
    """The functions of ``source``, parsed once (when the first of them is compiled)."""
    return {f.name: f for f in ast.parse(source).body if isinstance(f, ast.FunctionDef)}


def _intrinsic(source: str, name: str, params: tuple[str, ...], contract: bool,
               sincos: bool = False) -> Callable:
    from numba.core import types
    from numba.extending import intrinsic

    def typer(typingctx, *tys):
        body = _functions(source)[name].body
        return types.none(*tys), lambda context, builder, sig, args: _lower(
            params, body, context, builder, sig, args, contract, sincos)

    # numba reads the arguments of an intrinsic from its signature: spell them out
    args = ", ".join(f"a{i}" for i in range(len(params)))
    scope: dict[str, Any] = {"typer": typer}
    exec(f"def run(typingctx, {args}):\n    return typer(typingctx, {args})\n", scope)
    return intrinsic(scope["run"])


_FCMP = {ast.Eq: "==", ast.Lt: "<", ast.Gt: ">", ast.LtE: "<=", ast.GtE: ">="}
_MATH = {"sin": "llvm.sin", "cos": "llvm.cos", "floor": "llvm.floor"}


def _lower(params, body, context, builder, sig, args, contract=False, sincos=False):
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.np.arrayobj import make_array

    dbl = ir.DoubleType()
    arrays = {p: (ty, make_array(ty)(context, builder, v))
              for p, ty, v in zip(params, sig.args, args)}
    flags = ("contract",) if contract else ()
    trig: dict[int, tuple[Any, Any, Any]] = {}  # id(argument) -> (argument, sin, cos)

    def pointer(node):
        name = node.value.id
        idx = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
        ty, ary = arrays[name]
        inds = [context.get_constant(types.intp, int(i.value)) for i in idx]
        return cgutils.get_item_pointer(context, builder, ty, ary, inds)

    def intrinsic(name, x):
        return builder.call(builder.module.declare_intrinsic(name, [dbl]), [x])

    def polynomial(x):
        """The sine and cosine of the value ``x`` by :data:`_SINCOS_BODY` (libm calls
        inside it, for the large angles)."""
        if id(x) not in trig:
            env = {"x": x}
            for stmt in _SINCOS_BODY:
                env[stmt.targets[0].id] = value(stmt.value, env, False)
            trig[id(x)] = (x, env["s"], env["c"])
        return trig[id(x)][1:]

    def value(node, env, poly):
        if isinstance(node, ast.BinOp):
            a, b = value(node.left, env, poly), value(node.right, env, poly)
            op = {ast.Add: builder.fadd, ast.Sub: builder.fsub, ast.Mult: builder.fmul}
            return op[type(node.op)](a, b, flags=flags)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return builder.fneg(value(node.operand, env, poly))
        if isinstance(node, ast.Constant):
            return ir.Constant(dbl, float(node.value))
        if isinstance(node, ast.Name):
            return env[node.id]
        if isinstance(node, ast.Subscript):  # one load per item until it is stored to
            key = ast.dump(node)
            if key not in loads:
                loads[key] = (node.value.id, builder.load(pointer(node)))
            return loads[key][1]
        if isinstance(node, ast.Call):
            (arg,) = node.args
            x = value(arg, env, poly)
            if isinstance(node.func, ast.Name) and node.func.id == "abs":
                return intrinsic("llvm.fabs", x)
            if poly and node.func.attr in ("sin", "cos"):
                return polynomial(x)[node.func.attr == "cos"]
            return intrinsic(_MATH[node.func.attr], x)
        if isinstance(node, ast.IfExp):
            test = node.test
            cond = builder.fcmp_ordered(_FCMP[type(test.ops[0])], value(test.left, env, poly),
                                        value(test.comparators[0], env, poly))
            # a value a branch creates (a load, a sine) exists in that branch only: each
            # branch starts from, and the join returns to, the caches of before
            before = dict(loads), dict(trig)
            with builder.if_else(cond) as (then, otherwise):
                with then:
                    yes, yes_block = value(node.body, env, poly), builder.block
                _restore(before)
                with otherwise:
                    no, no_block = value(node.orelse, env, poly), builder.block
                _restore(before)
            phi = builder.phi(dbl)
            phi.add_incoming(yes, yes_block)
            phi.add_incoming(no, no_block)
            return phi
        raise NotImplementedError(f"generated code: unsupported {ast.dump(node)[:80]}")

    def _restore(caches):
        loads.clear()
        loads.update(caches[0])
        trig.clear()
        trig.update(caches[1])

    names: dict[str, Any] = {}
    loads: dict[str, tuple[str, Any]] = {}
    for stmt in body:
        if isinstance(stmt, ast.Return):
            break
        (target,) = stmt.targets
        if isinstance(target, ast.Name):
            names[target.id] = value(stmt.value, names, sincos)
        else:
            builder.store(value(stmt.value, names, sincos), pointer(target))
            for key in [k for k, (array, _) in loads.items() if array == target.value.id]:
                del loads[key]
    return context.get_dummy_value()


# sin and cos of one angle by one range reduction and two polynomials (musl's __rem_pio2
# medium case, __sin and __cos: errors below one ulp for |x| ≤ 1e5; beyond, math.sin/cos)
_SINCOS = """\
{k} = math.floor({x} * 6.36619772367581382433e-01 + 0.5)
{rh} = {x} - {k} * 1.57079632673412561417e+00
{wt} = {k} * 6.07710050650619224932e-11
{r} = {rh} - {wt}
{y} = ({rh} - {r}) - {wt}
{z} = {r} * {r}
{w} = {z} * {z}
{v} = {z} * {r}
{ps} = 8.33333333332248946124e-03 + {z} * (-1.98412698298579493134e-04 + {z} * \
2.75573137070700676789e-06) + {z} * {w} * (-2.50507602534068634195e-08 + {z} * \
1.58969099521155010221e-10)
{sr} = {r} - (({z} * (0.5 * {y} - {v} * {ps}) - {y}) - {v} * (-1.66666666666666324348e-01))
{pc} = {z} * (4.16666666666666019037e-02 + {z} * (-1.38888888888741095749e-03 + {z} * \
2.48015872894767294178e-05)) + {w} * {w} * (-2.75573143513906633035e-07 + {z} * \
(2.08757232129817482790e-09 + {z} * (-1.13596475577881948265e-11)))
{hz} = 0.5 * {z}
{wc} = 1.0 - {hz}
{cr} = {wc} + (((1.0 - {wc}) - {hz}) + ({z} * {pc} - {r} * {y}))
{m} = {k} - 4.0 * math.floor({k} * 0.25)
{sq} = {sr} if {m} == 0.0 else ({cr} if {m} == 1.0 else (-{sr} if {m} == 2.0 else -{cr}))
{cq} = {cr} if {m} == 0.0 else (-{sr} if {m} == 1.0 else (-{cr} if {m} == 2.0 else {sr}))
{s} = math.sin({x}) if abs({x}) > 100000.0 else {sq}
{c} = math.cos({x}) if abs({x}) > 100000.0 else {cq}
"""
#: the temporaries of :func:`sincos_text`, the results ``s`` and ``c`` last
SINCOS_NAMES = ("k", "rh", "wt", "r", "y", "z", "w", "v", "ps", "sr", "pc", "hz", "wc", "cr",
                "m", "sq", "cq", "s", "c")


def sincos(x: float) -> tuple[float, float]:
    """:math:`(\\sin x, \\cos x)` as the generated code computes them (module notes of
    the generated kernels): the same operations in the same order, in Python.

    >>> s, c = sincos(2.0)
    >>> abs(s - math.sin(2.0)) < 1e-16 and abs(c - math.cos(2.0)) < 1e-16
    True
    """
    env = {"math": math, "x": float(x)}
    exec(_SINCOS_CODE, env)
    return env["s"], env["c"]


def sincos_text(x: str, names: dict[str, str]) -> str:
    """The lines computing :math:`\\sin x` and :math:`\\cos x` of the argument text ``x``
    (:func:`sincos`), with the temporaries named by ``names`` (a name for each of
    :data:`SINCOS_NAMES`; the results are ``names["s"]`` and ``names["c"]``)."""
    return _SINCOS.format(x=x, **names)


_SINCOS_X = sincos_text("x", {k: k for k in SINCOS_NAMES})  # on ``x``, results ``s``, ``c``
_SINCOS_CODE = compile(_SINCOS_X, "<sincos>", "exec")
#: its statements, as the translator lowers them for ``compile_function(..., sincos=True)``
_SINCOS_BODY = ast.parse(_SINCOS_X).body
