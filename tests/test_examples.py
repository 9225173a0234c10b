"""The Python examples of examples/ run, and say what they claim."""

import pathlib
import runpy

import numpy as np
import pytest

EXAMPLES = pathlib.Path(__file__).parent.parent / "examples"


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.py")), ids=lambda p: p.stem)
def test_every_python_example_runs(path, capsys):
    runpy.run_path(str(path), run_name="__main__")
    assert capsys.readouterr().out


def test_visual_servoing_example_decays_as_exp_minus_kt(capsys):
    """With L̂ = L(s, Z) at the current features and true depths, ṡ = L v_c = −k LL⁺(s − s*):
    ‖e(t)‖ = ‖e(0)‖e^{−kt} up to the part of e outside the range of the 8×6 L (here < 1e-4
    of it), and the camera ends at the goal. A flipped sign or a wrong L would diverge or
    decay at another rate."""
    ns = runpy.run_path(str(EXAMPLES / "visual_servoing.py"), run_name="__main__")
    res, k = ns["res"], ns["law"].k
    e = res.error_norm()
    np.testing.assert_allclose(e, e[0] * np.exp(-float(k) * res.t), rtol=1e-3)
    assert e[0] > 50.0                                     # a real displacement to remove
    np.testing.assert_allclose(res.position[-1], ns["T_goal"][:3, 3], atol=2e-3)
