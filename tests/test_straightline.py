"""Straight-line functions compiled through LLVM (models/_straightline.py), cached with
their generated module: named after it, at the line of their text, entries keyed."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("numba")

from roboctrl._cache import generated_module  # noqa: E402
from roboctrl.models._straightline import compile_function  # noqa: E402

SOURCE = "\n".join([
    '"""A generated module."""',
    "import math",
    "",
    "def k_other(x, out):",
    "    out[0] = x[0]",
    "",
    "def k_f(x, p, out):",
    "    t0 = math.sin(x[0]) * p[0] - 0.425 * x[1]",
    "    out[0] = t0 * t0 + math.cos(x[1])",
    "    out[1] = -t0",
    "    return out",
    ""])


def test_a_function_of_a_generated_module_is_cached_under_its_key(tmp_path, monkeypatch):
    monkeypatch.setenv("ROBOCTRL_CACHE", str(tmp_path / "rc"))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "nb"))
    module = generated_module("rc_straightline", SOURCE, key="t1")
    source = open(module.__file__, encoding="utf-8").read()
    with pytest.raises(ValueError, match="key: a function cached with its module needs a key"):
        compile_function(source, "k_f", module=module)
    f = compile_function(source, "k_f", module=module, key="t1+translator")
    # named after the module, at the line of its text there (its symbol, its entry)
    assert f.py_func.__module__ == module.__name__ and f.py_func.__qualname__ == "k_f"
    line = source.splitlines().index("def k_f(x, p, out):") + 1
    assert f.py_func.__code__.co_firstlineno == line
    x, p = np.array([0.7, -1.2]), np.array([1.3])
    out, ref = np.empty(2), np.empty(2)
    f(x, p, out)
    module.k_f(x, p, ref)
    np.testing.assert_array_equal(out, ref)
    t0 = math.sin(0.7) * 1.3 - 0.425 * -1.2
    np.testing.assert_allclose(out, [t0 * t0 + math.cos(-1.2), -t0], rtol=1e-15)
    entries = sorted(p.name for p in (tmp_path / "nb").glob("rc-*/*"))
    assert entries == [f"{module.__name__}.k_f-{line}.py{_abi()}.1.nbc",
                       f"{module.__name__}.k_f-{line}.py{_abi()}.nbi"], entries


def test_a_function_without_a_module_is_not_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "nb"))
    f = compile_function(SOURCE, "k_f")
    out = np.empty(2)
    f(np.array([0.7, -1.2]), np.array([1.3]), out)
    assert f.py_func.__qualname__.startswith("k_f_")  # a unique name: one per process
    assert not (tmp_path / "nb").exists() or not list((tmp_path / "nb").rglob("*k_f*"))


def _abi():
    import sys

    return f"{sys.version_info[0]}{sys.version_info[1]}{getattr(sys, 'abiflags', '')}"


def test_contraction_fuses_multiply_adds_and_keeps_nan():
    """contract=True: products and the sums they feed become fused multiply–adds where the
    processor has them (one rounding: the exact a*b + c, where the text rounds a*b first),
    NaN still propagates; without it the result is the Python text's bit for bit."""
    src = "def k_g(x, out):\n    out[0] = x[0] * x[1] + x[2]\n    return out\n"
    plain, fused = compile_function(src, "k_g"), compile_function(src, "k_g", contract=True)
    a = 1.0 + 2.0 ** -30
    x = np.array([a, a, -(1.0 + 2.0 ** -29)])  # a*a + c = 2^-60 exactly; a*a rounds it away
    out = np.empty(1)
    plain(x, out)
    assert out[0] == x[0] * x[1] + x[2] == 0.0
    fused(x, out)
    if "vfmadd" in "".join(fused.inspect_asm().values()):  # x86-64 with FMA3
        assert out[0] == 2.0 ** -60
    else:
        assert out[0] in (0.0, 2.0 ** -60)
    fused(np.array([np.nan, 1.0, 1.0]), out)
    assert np.isnan(out[0])


def test_sincos_compiles_sine_and_cosine_as_the_polynomial_form(rng):
    """sincos=True: math.sin and math.cos of the same item share one range reduction and two
    polynomials — the numbers of roboctrl.models._straightline.sincos, within an ulp of
    libm (libm itself beyond 1e5) — and NaN and infinities give NaN; without the option the
    function calls libm (the interpreted text's numbers exactly)."""
    from roboctrl.models._straightline import sincos

    src = ("def k_t(x, out):\n    s = math.sin(x[0])\n    out[0] = s\n"
           "    out[1] = math.cos(x[0])\n    out[2] = math.sin(x[1]) * 2.0\n    return out\n")
    poly, libm = compile_function(src, "k_t", sincos=True), compile_function(src, "k_t")
    x = np.concatenate([rng.uniform(-40.0, 40.0, 3000), rng.uniform(-1e5, 1e5, 500),
                        [0.0, -0.0, math.pi / 2, 3e5, -7.5e6, 1e300]])
    out, ref = np.empty(3), np.empty(3)
    eps = np.finfo(float).eps
    for v in x:
        poly(np.array([v, -v]), out)
        libm(np.array([v, -v]), ref)
        assert ref[0] == math.sin(v) and ref[1] == math.cos(v)
        s, c = sincos(v)
        assert (out[0], out[1]) == (s, c) and out[2] == 2.0 * sincos(-v)[0]
        for got, want in ((out[0], ref[0]), (out[1], ref[1])):  # an ulp (absolute near 0)
            assert abs(got - want) <= eps * max(abs(want), 2.0 ** -20), (v, got, want)
    for bad in (math.nan, math.inf, -math.inf):
        poly(np.array([bad, 0.0]), out)
        assert math.isnan(out[0]) and math.isnan(out[1])
    assert "sin" in "".join(libm.inspect_asm().values())


@pytest.mark.parametrize("sincos", [False, True])
def test_values_made_in_a_branch_are_not_reused_after_it(sincos):
    """A load or a sine made inside one branch of a conditional expression exists in that
    branch only: a later use outside it loads or computes again (the caches of the
    translator return to what they held before the branch)."""
    src = ("def k_b(x, out):\n"
           "    t = x[0] if x[1] > 0.0 else x[2]\n"
           "    out[0] = t + x[2]\n"
           "    u = math.sin(x[3]) if x[1] > 0.0 else 0.0\n"
           "    out[1] = u + math.cos(x[3]) + math.sin(x[3])\n"
           "    return out\n")
    f = compile_function(src, "k_b", sincos=sincos)
    out = np.empty(2)
    for x1 in (1.0, -1.0):
        x = np.array([1.5, x1, 2.5, 0.7])
        f(x, out)
        t = 1.5 if x1 > 0 else 2.5
        u = math.sin(0.7) if x1 > 0 else 0.0
        np.testing.assert_allclose(out, [t + 2.5, u + math.cos(0.7) + math.sin(0.7)],
                                   rtol=1e-15)
