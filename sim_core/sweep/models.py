"""What a sweep evaluates: the driveline simulation, or the Ishigami function.

The Ishigami-Homma function is the standard check of global-sensitivity methods (its
Sobol' indices are known in closed form); running it through the same spec, design,
Dask and Parquet machinery verifies the sweep's sensitivity analysis on any cluster.
The function itself comes from SALib (SALib.test_functions.Ishigami).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

if TYPE_CHECKING:
    from ..yaml_lines import YamlFile
    from .spec import SweepSpec


@dataclass(frozen=True)
class Model:
    name: str
    uses_vehicle: bool
    output_names: Callable[[], list[str]]
    check_spec: Callable[["SweepSpec", "YamlFile", dict], None]


def _driveline_outputs() -> list[str]:
    from .evaluate import driveline_output_names

    return driveline_output_names()


def _check_driveline(spec: "SweepSpec", f: "YamlFile", extra: dict) -> None:
    from .spec import check_vehicle_keys

    check_vehicle_keys(spec, f, extra)


ISHIGAMI_INPUTS = ("x1", "x2", "x3")


def _check_ishigami(spec: "SweepSpec", f: "YamlFile", extra: dict) -> None:
    if extra:
        raise f.error(("model",), "the ishigami model takes no --set overrides")
    names = spec.input_names
    if tuple(sorted(names)) != ISHIGAMI_INPUTS:
        raise f.error(("parameters",), f"the ishigami model takes exactly x1, x2, x3 (got {', '.join(names)})")
    for ps in spec.parameters:
        if ps.is_text:
            raise f.error(("parameters", ps.key), "wrong type: the ishigami inputs are numbers")


def evaluate_ishigami(values: list[dict[str, Any]]) -> list[dict[str, float]]:
    import numpy as np
    from SALib.test_functions import Ishigami

    x = np.array([[v[k] for k in ISHIGAMI_INPUTS] for v in values], dtype=float).reshape(-1, 3)
    return [{"y": float(y)} for y in Ishigami.evaluate(x)]


MODELS = {
    "driveline": Model("driveline", True, _driveline_outputs, _check_driveline),
    "ishigami": Model("ishigami", False, lambda: ["y"], _check_ishigami),
}


def get_model(name: Any) -> Model:
    if name not in MODELS:
        raise KeyError(f"unknown model {name!r} (have: {', '.join(MODELS)})")
    return MODELS[name]
