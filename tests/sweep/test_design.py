"""Designs: sizes, reproducibility, and that draws follow the stated distributions."""
from __future__ import annotations

import numpy as np
import pytest

from sim_core.sweep import load_spec
from sim_core.sweep.design import build_design, expected_size

from .conftest import write_spec

HEAD = """\
name: d
model: ishigami
design:
{design}
parameters:
  x1: {x1}
  x2: {{range: [-1.0, 3.0]}}
  x3: {{values: [1, 2, 5]}}
outputs: [y]
"""


def design(tmp_path, d: str, x1: str = "{range: [0.0, 1.0], points: 3}", x3: str | None = None):
    text = HEAD.format(design=d, x1=x1)
    if x3 is not None:
        text = text.replace("{values: [1, 2, 5]}", x3)
    s = load_spec(write_spec(tmp_path, text))
    return s, build_design(s)


def test_grid_is_the_full_factorial_in_order(tmp_path):
    text = HEAD.format(design="  method: grid", x1="{range: [0.0, 1.0], points: 3}").replace(
        "{range: [-1.0, 3.0]}", "{range: [-1.0, 3.0], points: 2}")
    s = load_spec(write_spec(tmp_path, text))
    d = build_design(s)
    assert d.size == expected_size(s) == 3 * 2 * 3 and d.unit is None
    assert [v["x1"] for v in d.values[:6:3]] == [0.0, 0.0] and d.values[0] == {"x1": 0.0, "x2": -1.0, "x3": 1.0}
    assert d.values[-1] == {"x1": 1.0, "x2": 3.0, "x3": 5.0}
    assert len({tuple(v.values()) for v in d.values}) == d.size


def test_monte_carlo_is_seeded_and_follows_each_distribution(tmp_path):
    x1 = "{distribution: normal, mean: 10.0, std: 2.0}"
    s, d = design(tmp_path, "  method: monte_carlo\n  samples: 4000\n  seed: 7", x1=x1)
    _, d2 = design(tmp_path, "  method: monte_carlo\n  samples: 4000\n  seed: 7", x1=x1)
    _, d3 = design(tmp_path, "  method: monte_carlo\n  samples: 4000\n  seed: 8", x1=x1)
    assert d.values == d2.values and d.values != d3.values
    x1v = np.array([v["x1"] for v in d.values])
    x2v = np.array([v["x2"] for v in d.values])
    x3v = np.array([v["x3"] for v in d.values])
    assert x1v.mean() == pytest.approx(10.0, abs=0.15) and x1v.std() == pytest.approx(2.0, rel=0.05)
    assert x2v.min() >= -1.0 and x2v.max() <= 3.0 and x2v.mean() == pytest.approx(1.0, abs=0.08)
    assert set(x3v) == {1.0, 2.0, 5.0} and abs((x3v == 5.0).mean() - 1 / 3) < 0.04


def test_truncated_normal_and_triangular_stay_in_their_range(tmp_path):
    x1 = "{distribution: normal, mean: 0.0, std: 1.0, range: [-0.5, 2.0]}"
    x3 = "{distribution: triangular, range: [0.0, 4.0], mode: 3.0}"
    s, d = design(tmp_path, "  method: monte_carlo\n  samples: 4000", x1=x1, x3=x3)
    x1v = np.array([v["x1"] for v in d.values])
    x3v = np.array([v["x3"] for v in d.values])
    assert x1v.min() >= -0.5 and x1v.max() <= 2.0 and x1v.min() < -0.45
    assert x3v.min() >= 0 and x3v.max() <= 4.0 and x3v.mean() == pytest.approx(7.0 / 3.0, abs=0.06)


def test_sobol_and_morris_sizes(tmp_path):
    x3 = "{range: [0.0, 1.0]}"
    s, d = design(tmp_path, "  method: sobol\n  samples: 16", x1="{range: [0.0, 1.0]}", x3=x3)
    assert d.size == expected_size(s) == 16 * (3 + 2) and d.unit.shape == (80, 3)
    s, d = design(tmp_path, "  method: sobol\n  samples: 16\n  second_order: true", x1="{range: [0.0, 1.0]}", x3=x3)
    assert d.size == 16 * (2 * 3 + 2)
    s, d = design(tmp_path, "  method: morris\n  samples: 10\n  levels: 6", x1="{range: [0.0, 1.0]}", x3=x3)
    assert d.size == expected_size(s) == 10 * 4
    # morris moves one input at a time along each trajectory
    steps = np.abs(np.diff(d.unit.reshape(10, 4, 3), axis=1)) > 0
    assert (steps.sum(axis=2) == 1).all()
