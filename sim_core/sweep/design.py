"""Designs of experiments: which variants a sweep runs.

Every design is drawn in the unit cube (one coordinate 0..1 per input) and mapped to the
inputs' ranges or distributions by their inverse distribution functions
(:meth:`ParameterSpec.ppf`), so one mapping serves all four designs:

* ``grid``: full factorial of each input's points (or values);
* ``monte_carlo``: independent random draws (numpy, seeded);
* ``sobol``: Saltelli's scheme on a scrambled Sobol' sequence (SALib), N (D + 2) runs,
  or N (2D + 2) with second-order indices;
* ``morris``: r one-at-a-time trajectories on a p-level grid (SALib), r (D + 1) runs.

SALib's analyses (sensitivity.py) take the same unit-cube problem.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from .spec import SweepSpec


@dataclass(frozen=True)
class Design:
    method: str
    names: tuple[str, ...]
    values: tuple[dict[str, Any], ...]  # per variant, in variant-index order
    unit: np.ndarray | None  # (variants, inputs) unit-cube points; None for a grid

    @property
    def size(self) -> int:
        return len(self.values)


def unit_problem(spec: SweepSpec) -> dict:
    """The SALib problem: every input on 0..1 (mapped to its distribution afterwards)."""
    names = list(spec.input_names)
    return {"num_vars": len(names), "names": names, "bounds": [[0.0, 1.0]] * len(names)}


def build_design(spec: SweepSpec) -> Design:
    d = spec.design
    names = spec.input_names
    if d.method == "grid":
        levels = [p.grid_levels() for p in spec.parameters]
        values = tuple(dict(zip(names, combo)) for combo in itertools.product(*levels))
        return Design("grid", names, values, None)
    if d.method == "monte_carlo":
        unit = np.random.default_rng(d.seed).random((d.samples, len(names)))
    elif d.method == "sobol":
        import warnings

        from SALib.sample import sobol

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the power-of-2 rule is checked in the spec
            unit = sobol.sample(unit_problem(spec), d.samples, calc_second_order=d.second_order,
                                scramble=True, seed=d.seed)
    else:
        from SALib.sample import morris

        unit = morris.sample(unit_problem(spec), d.samples, num_levels=d.levels, seed=d.seed)
    columns = [p.ppf(unit[:, j]) for j, p in enumerate(spec.parameters)]
    values = tuple({n: _plain(col[i]) for n, col in zip(names, columns)} for i in range(unit.shape[0]))
    return Design(d.method, names, values, unit)


def expected_size(spec: SweepSpec) -> int:
    d, k = spec.design, len(spec.parameters)
    if d.method == "grid":
        return int(np.prod([len(p.grid_levels()) for p in spec.parameters]))
    if d.method == "monte_carlo":
        return d.samples
    if d.method == "sobol":
        return d.samples * (2 * k + 2 if d.second_order else k + 2)
    return d.samples * (k + 1)


def _plain(v: Any) -> Any:
    return v if isinstance(v, str) else float(v)
