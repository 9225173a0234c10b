"""Moved: the sweep file is read by :mod:`roboctrl.scenario.sweep` (``load_sweep``,
``run_sweep_file``) and its outputs written by :mod:`roboctrl.study.outputs`."""

from __future__ import annotations

from .._deprecated import moved

__all__: list[str] = []


def _new_home():  # the deprecation shim's lazy import (listed in tests/test_layers.py)
    from ..scenario import sweep

    return sweep


__getattr__ = moved(__name__, ("load_sweep", "run_sweep_file"), _new_home)
