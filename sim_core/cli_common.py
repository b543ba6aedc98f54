"""Building blocks every `driveline` command shares: the user-facing error, the
--params/--set and --integrator/--step options, JSON output, the --out folder.

A module of its own so that the commands (sim_core/commands.py and the plug-ins of
can_bridge and ros_driveline) and the entry point (sim_core/cli.py) import it, and
not each other.
"""
from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
from typing import Any

from .params import VehicleModel, load_params, parse_override


class CommandError(Exception):
    """A user-facing error: printed without a traceback, exit status 2."""


def add_params_options(p: argparse.ArgumentParser) -> None:
    """--params FILE and --set dotted.key=value, shared by every command."""
    p.add_argument("--params", metavar="FILE", help="vehicle parameter file (YAML/TOML); default: built-in reference vehicle")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="override one parameter, e.g. --set clutch.mu_kinetic=0.25 (repeatable)")


def add_integrator_options(p: argparse.ArgumentParser, auto: bool = False) -> None:
    """--integrator rk4|fast (|auto: many variants) and --step S, shared by the commands that simulate."""
    p.add_argument("--integrator", choices=("rk4", "fast", "auto") if auto else ("rk4", "fast"), default="rk4",
                   help="rk4: fixed 10 us RK4, the study's reference (default); fast: the implicit "
                        "energy-consistent integrator with adaptive sub-steps, >= 20x faster (docs/performance.md)"
                        + ("; auto: fast, and RK4 for a variant where fast gives up or the clutch re-slips "
                           "(docs/sweeps.md; --step is then RK4's)" if auto else ""))
    p.add_argument("--step", type=float, metavar="S",
                   help="step [s]: the RK4 step (default 1e-5, 1e-7 .. 1e-4), or the fast integrator's macro "
                        "step, its output grid (default 5e-4, 1e-5 .. 2e-3)")


def integration_from_args(args: argparse.Namespace) -> tuple[str, float | None]:
    """(integrator, step_s or None for its default), validated."""
    from .simulator import check_step_s

    integrator = getattr(args, "integrator", "rk4")
    step = getattr(args, "step", None)
    if step is not None:
        try:
            check_step_s(step, "rk4" if integrator == "auto" else integrator)
        except ValueError as exc:
            # auto's fast runs keep their own grid: --step is the step of its RK4 runs
            what = "--step (with --integrator auto: the step of the RK4 runs)" if integrator == "auto" else "--step"
            raise CommandError(f"{what}: {exc}") from None
    return integrator, step


THERMAL_PREFIX = "clutch_thermal."


def params_from_args(args: argparse.Namespace, scenario_run: bool = False, thermal: bool = False) -> VehicleModel:
    """--params and --set; ``scenario_run``: refuse an override the scenario replaces
    (it would change nothing, silently); ``thermal``: the run has a thermal clutch (the
    file's section, else the reference clutch's), so ``--set clutch_thermal.KEY`` applies
    to it even when the file has no such section."""
    from .params import refuse_scenario_set_override

    overrides = dict(parse_override(s) for s in getattr(args, "set", []) or [])
    if scenario_run:
        for key, value in overrides.items():
            refuse_scenario_set_override(key, value)
    from .thermal import refuse_ignored_by_thermal, with_thermal

    if not thermal:
        params = load_params(getattr(args, "params", None), overrides)
    else:
        from .params import with_overrides

        heat = {k: v for k, v in overrides.items() if k.startswith(THERMAL_PREFIX)}
        params = with_thermal(load_params(getattr(args, "params", None),
                                          {k: v for k, v in overrides.items() if k not in heat}))
        params = with_overrides(params, heat) if heat else params
    refuse_ignored_by_thermal(params, overrides)  # the run's clutch, or a file's own clutch_thermal section
    return params


def to_jsonable(obj: Any) -> Any:
    """Plain JSON types; NaN/inf become null (strict JSON)."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def print_json(obj: Any) -> None:
    print(json.dumps(to_jsonable(obj), indent=2))


def out_dir(args: argparse.Namespace) -> Path | None:
    """The --out folder, made if need be; one error line (CommandError) if it cannot be.
    Commands call it before their work, so a bad --out costs nothing."""
    if getattr(args, "out", None):
        d = Path(args.out)
        if d.exists() and not d.is_dir():
            raise CommandError(f"--out {d}: exists and is not a folder")
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CommandError(f"--out {d}: cannot make the folder ({exc.strerror or exc})") from None
        if not os.access(d, os.W_OK | os.X_OK):
            raise CommandError(f"--out {d}: the folder is not writable")
        return d
    return None


def os_error_text(exc: OSError) -> str:
    """'afile/x.yaml: Not a directory' rather than "[Errno 20] Not a directory: 'afile/x.yaml'"."""
    if exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}" + (f" (-> {exc.filename2})" if exc.filename2 else "")
    return str(exc) or type(exc).__name__


def positive_int(text: str) -> int:
    """argparse type of a count (--jobs): an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {n}")
    return n
