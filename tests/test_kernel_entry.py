"""`kernel.entry`: the compiled form a shared loop calls through a pointer, one per kernel."""

import gc

import numpy as np

from roboctrl.kernel import entry, jit


def _scaled(c):
    def reference(t, P, out):
        out[0] = c * t

    return jit(reference, cache=False)


def _value(fn, t=2.0):
    out = np.zeros(1)
    fn(t, np.zeros(1), out)
    return out[0]


def test_keyless_kernels_each_get_their_own_entry_even_after_one_is_freed():
    a = _scaled(3.0)
    ea = entry(a, "")
    assert entry(a, "") is ea and _value(ea) == 6.0
    del a, ea
    gc.collect()
    # a new closure (possibly at the freed one's address) runs its own code
    for c in (5.0, 7.0):
        b = _scaled(c)
        assert _value(entry(b, "")) == 2.0 * c


def test_a_keyed_closure_is_compiled_once_per_key_and_runs_as_its_dispatcher():
    a = _scaled(4.0)
    key = "tests.test_kernel_entry._scaled(4.0)"
    e = entry(a, key)
    assert entry(a, key) is e
    for t in (0.0, 1.5, -2.0):
        assert _value(e, t) == _value(a, t) == 4.0 * t
