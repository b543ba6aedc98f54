"""sim_core's sub-commands of `driveline`: simulate, modes, study, abuse, validate, calibrate, sweep, durability."""
from __future__ import annotations

import argparse
import math
import os
import sys

from .cli_common import (CommandError, add_integrator_options, add_params_options, integration_from_args, out_dir,
                  params_from_args, positive_int, print_json)


MAX_WORKERS_PER_CORE = 4  # sweep --workers, study --jobs: local worker processes per core, at most


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run a scenario (default: nominal snap-start) and print the peak table")
    add_params_options(p)
    p.add_argument("--scenario", default="snap_start",
                   help="built-in scenario name or YAML file (built in: snap_start, snap_start_reverse, rolling_back_drop, "
                        "impact_forward_stop, impact_reverse)")
    from .batch import HISTORY_LIMIT_BYTES, max_duration_s

    p.add_argument("--duration", type=float, metavar="S",
                   help=f"override the scenario's duration; every channel is kept in memory, limit "
                        f"{HISTORY_LIMIT_BYTES / 1024**3:g} GiB: at most {max_duration_s():.0f} s at the built-in "
                        f"scenarios' 0.1 ms record interval (refused up front beyond)")
    add_integrator_options(p)
    p.add_argument("--targets", choices=("paper", "measured"),
                   help="targets table of the nominal snap-start: the paper's, or the study's measured test car "
                        "(default: measured for --params measured_car, else paper)")
    p.add_argument("--out", metavar="DIR", help="write the PNG plots here")
    p.add_argument("--history", choices=("csv", "parquet"),
                   help="also write the full histories to --out: every channel at the record interval (the nominal "
                        "5 s run: 50 MB of CSV, 19 MB of Parquet)")
    p.add_argument("--thermal", action="store_true",
                   help="a thermal clutch: the parameter set's clutch_thermal section, or the reference clutch's "
                        "(sim_core/data/clutch_thermal.yaml); temperatures as channels and in the JSON (docs/abuse.md)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("modes", help="natural frequencies, mode shapes and modal damping of the free linear system")
    add_params_options(p)
    p.add_argument("--out", metavar="DIR", help="write the mode-shape plot here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_modes)

    from . import studies

    p = sub.add_parser("study", help="one of the study's parametric families, as a table and an overlay plot")
    add_params_options(p)
    p.add_argument("name", choices=sorted(studies.STUDIES) + [studies.CLUTCH_LAW, "reserve", "absorber"]
                   + list(studies.BEYOND) + ["abuse-events"],
                   help=f"which family; {studies.CLUTCH_LAW} runs all five under both clutch slip-torque laws; "
                        "reserve: peaks, t_c, lock-up and slip energy against the clutch's torque reserve and the "
                        "release ramp, beside the single-mode estimate; absorber: palliative absorbers (location, "
                        "inertia ratio, tuning; docs/absorbers.md); impact-speed, impact-reverse-speed: the "
                        "impact manoeuvres at 1, 2, 3 m/s; facing-temperature: the snap-start on a thermal clutch "
                        "soaked at 40-400 C; abuse-events: 1, 5, 10, 20 repeated snap-starts 30 s apart "
                        "(docs/abuse.md)")
    p.add_argument("--out", metavar="DIR", help="write the overlay plot and table here")
    p.add_argument("--jobs", type=positive_int, default=None, help="worker processes (default: all cores)")
    add_integrator_options(p, auto=True)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_study)

    p = sub.add_parser("abuse", help="repeated abuse: N events in a row on the thermal clutch, cooling between "
                                     "(the fade table and a plot; docs/abuse.md)")
    add_params_options(p)
    p.add_argument("--scenario", default="snap_start", help="the event (built-in name or YAML; default snap_start)")
    p.add_argument("--events", type=int, default=5, help="how many (default 5)")
    p.add_argument("--interval", type=float, default=30.0, metavar="S",
                   help="start to start [s] (default 30): the clutch cools for the rest after each event")
    p.add_argument("--event-duration", type=float, default=3.0, metavar="S",
                   help="each event's simulated time [s] (default 3: a snap-start's slip ends within 1 s)")
    p.add_argument("--start-temperature", type=float, metavar="C",
                   help="every body of the clutch soaked at this temperature before the first event "
                        "(default: the clutch_thermal section's)")
    p.add_argument("--out", metavar="DIR", help="write the plot here")
    add_integrator_options(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_abuse)

    p = sub.add_parser("validate", help="compare a simulation with measured wheel-torque histories (CSV: time, LH, RH)")
    add_params_options(p)
    p.add_argument("measured", help="CSV file with columns time_s, lh_nm, rh_nm (a header row is allowed)")
    p.add_argument("--scenario", default="snap_start")
    add_integrator_options(p)
    p.add_argument("--out", metavar="DIR", help="write the comparison plot here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("sweep", help="a parametric sweep from a YAML spec (grid, Monte Carlo, Sobol, Morris) on Dask")
    add_params_options(p)
    p.add_argument("spec", help="sweep spec (YAML), e.g. examples/sweep_clutch_spread.yaml; see docs/sweeps.md")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on an existing Dask cluster, e.g. tcp://127.0.0.1:8786 (default: a local cluster)")
    p.add_argument("--workers", type=int, metavar="N", help="local cluster worker processes (default: all cores)")
    p.add_argument("--out", metavar="DIR", help="results directory (default: out/sweep_NAME)")
    p.add_argument("--resume", action="store_true", help="continue the sweep already in --out (runs only missing rows)")
    p.add_argument("--chunk-size", type=int, metavar="N",
                   help="variants per Dask task (default: automatic; an RK4 sweep one lock-step block of 16 once "
                        "every worker gets one, a fast or auto sweep about 0.5 s of work, otherwise at most 8)")
    p.add_argument("--timeout", type=float, default=30.0, metavar="S",
                   help="seconds to wait for the scheduler and its first worker (default 30)")
    p.add_argument("--max-hours", type=float, default=24.0, metavar="H",
                   help="refuse a sweep estimated to run longer (one variant is timed on a worker first; "
                        "default 24)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("durability", help="fatigue over a vehicle life: a duty cycle of events summed by Miner's rule")
    add_params_options(p)
    p.add_argument("duty", help="duty cycle (YAML), e.g. examples/duty_cycle_240000km.yaml; see docs/sweeps.md")
    p.add_argument("--out", metavar="DIR", help="write the load-spectrum and damage-share plot here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_durability)

    p = sub.add_parser("calibrate", help="fit named parameters to measured wheel torques (least squares), "
                                         "with uncertainties and before/after plots")
    add_params_options(p)
    p.add_argument("measured", help="CSV file with columns time_s, lh_nm, rh_nm (as `validate` reads)")
    p.add_argument("--fit", metavar="KEY[,KEY...]", action="append", required=True,
                   help="dotted parameter keys to fit, e.g. left.tyre_stiffness_nm_per_rad (comma-separated or repeated)")
    p.add_argument("--bounds", metavar="KEY=LO:HI", nargs="+", action="extend", default=[],
                   help="search range of a fitted key (default: start / 4 .. start x 4; 0..1 for fractions)")
    p.add_argument("--scenario", default="snap_start", help="the manoeuvre the measurement is of")
    p.add_argument("--max-evaluations", type=int, default=200, metavar="N",
                   help="least-squares evaluations (each Jacobian costs one more simulation per key) before the "
                        "fit is declared not converged (default 200)")
    p.add_argument("--out", metavar="DIR", default="out/calibrate",
                   help="where the fitted parameter file and the plot go (default: out/calibrate)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_calibrate)


def _emit(args: argparse.Namespace, payload: dict, text: str, files: list[str]) -> int:
    """Print a command's result: JSON (with the files written) or text."""
    if args.json:
        payload["files"] = files
        print_json(payload)
    else:
        print(text)
        if files:
            print("\nwrote:\n  " + "\n  ".join(files))
    return 0


# -- simulate --------------------------------------------------------------------------
def cmd_simulate(args: argparse.Namespace) -> int:
    from .batch import simulate
    from .report import default_targets, measured_targets, peak_table_text, targets, targets_table_text
    from .scenario import load_scenario

    params = params_from_args(args, scenario_run=True, thermal=args.thermal)
    scenario = load_scenario(args.scenario)
    if args.history and not args.out:
        raise CommandError("--history writes to --out DIR: give one")
    if args.duration is not None:
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise CommandError("--duration must be a finite number > 0")
        scenario = scenario.replace(duration_s=args.duration)
    integrator, step = integration_from_args(args)
    d = out_dir(args)
    history = simulate(scenario, params, integrator=integrator, step_s=step)
    summary = history.summary()
    which = args.targets or default_targets(params)
    checks = []
    if scenario.name == "snap_start":
        checks = measured_targets(history) if which == "measured" else targets(history)
    files = []
    if d is not None:
        from .linear import modes
        from .plots import plot_history, plot_modes

        if args.history:
            write = history.write_csv if args.history == "csv" else history.write_parquet
            files.append(str(write(d / f"{scenario.name}_history.{args.history}")))
        files += [str(f) for f in plot_history(history, d, scenario.name)]
        files.append(str(plot_modes(modes(params), d)))
    from .durability import durability_dict, durability_text
    from .sweep.evaluate import clutch_slip_energy_j

    summary["clutch_slip_energy_j"] = clutch_slip_energy_j(history)
    own = _own_losses(history)
    if own:
        summary["element_losses_j"] = own
    summary.update(_clutch_rise(history, scenario))
    summary["durability"] = durability_dict(history)
    summary["scenario"] = scenario.name
    summary["targets"] = [c.as_dict() for c in checks]
    summary["targets_table"] = which if checks else None
    how = (f"driving at {scenario.vehicle_speed_m_s:g} m/s, clutch engaged" if scenario.clutch_engaged else
           f"engine held at {scenario.engine_speed_rpm:g} r/min, clamp ramp {scenario.clamp_ramp_text}")
    if scenario.kerb_distance_m is not None:
        how += f", kerb {scenario.kerb_distance_m:g} m {'ahead' if scenario.vehicle_speed_m_s > 0 else 'behind'}"
    text = [f"scenario: {scenario.name} ({scenario.gear} gear, {scenario.duration_s:g} s, {how}); "
            f"integrator {history.integrator}, step {history.step_s:g} s",
            f"parameters: {params.name} ({params.source})\n", peak_table_text(history),
            f"clutch slip energy: {summary['clutch_slip_energy_j'] / 1e3:.1f} kJ"
            + "".join(f"; {n}'s damper took {j:.2f} J" for n, j in own.items()),
            ("clutch engaged from the start: no clamp ramp, no t_c" if scenario.clutch_engaged
             else _clutch_rise_text(summary)) + "\n",
            durability_text(history)]
    if history.driveline.thermal is not None:
        from .thermal import temperatures_text

        text.append("\n" + temperatures_text(history))
    if any(e.law == "kerb" for e in history.driveline.couplings):
        from .impact import impact_dict, impact_text

        summary["impact"] = impact_dict(history)
        text.append("\n" + impact_text(history))
    if checks:
        title = ("measured test car vs this model (the study's wheel-force-transducer figures)" if which == "measured"
                 else "paper vs this model (nominal snap-start targets)")
        text += [f"\n{title}\n", targets_table_text(checks, "measured" if which == "measured" else "paper")]
    return _emit(args, summary, "\n".join(text), files)


def _own_losses(history) -> dict[str, float]:
    """The energy taken by each element that books its damper apart (the absorbers), J."""
    names = [e.name for e in history.driveline.couplings if e.own_loss]
    if not names:
        return {}
    eb = history.energy_balance()
    return {n: eb[f"{n}_loss_j"] for n in names}


def _clutch_rise(history, scenario) -> dict:
    """t_c (the clutch torque stops rising, after the clamp ramp starts), t_c / T3 and the
    torque reserve behind it (sim_core.reserve)."""
    from .reserve import clutch_torque_rise_time_s, third_mode, torque_reserve

    # clutch engaged from the start (the impacts): no clamp ramp, no t_c
    t_c = None if scenario.clutch_engaged else clutch_torque_rise_time_s(history, scenario.pedal_release_s)
    mode = third_mode(history.params, history.gear)
    res = torque_reserve(history.params)
    return {"clutch_rise_time_s": t_c, "clutch_rise_over_t3": None if t_c is None else t_c / mode.period_s,
            "third_mode_period_s": mode.period_s,
            "torque_reserve": {"static": res.static, "kinetic": res.kinetic, "engine_torque_nm": res.engine_torque_nm}}


def _clutch_rise_text(s: dict) -> str:
    r = s["torque_reserve"]
    reserve = (f"torque reserve {r['static']:.2f} static / {r['kinetic']:.2f} kinetic over the engine's "
               f"{r['engine_torque_nm']:.0f} N m")
    if s["clutch_rise_time_s"] is None:
        return f"clutch torque rise t_c: the clamp ramp has not ended; {reserve}"
    return (f"clutch torque rise t_c: {s['clutch_rise_time_s']:.4f} s after the clamp ramp starts = "
            f"{s['clutch_rise_over_t3']:.3f} T3 (3rd mode period {s['third_mode_period_s']:.3f} s); {reserve}")


# -- modes -----------------------------------------------------------------------------
def cmd_modes(args: argparse.Namespace) -> int:
    from .linear import modes
    from .report import modes_text

    params = params_from_args(args)
    d = out_dir(args)
    md = modes(params)
    files = []
    if d is not None:
        from .plots import plot_modes

        files.append(str(plot_modes(md, d)))
    from .linear import achieved_damping_ratios

    payload = {
        "dof": list(md.dof_names),
        "natural_frequencies_hz": md.natural_frequencies_hz,
        "mode_shapes": md.mode_shapes.T,  # one row per mode
        "modal_damping_ratios": md.modal_damping_ratios,
        "achieved_modal_damping_ratios": achieved_damping_ratios(md),
        "tyre_energy_fraction": md.tyre_energy_fraction,
        "element_damping": dict(zip(md.element_names, md.element_damping_nm_s_per_rad)),
        "mass_matrix": md.mass_matrix,
        "stiffness_matrix": md.stiffness_matrix,
        "modal_damping_matrix": md.modal_damping_matrix_physical,
        "fitted_damping_matrix": md.fitted_damping_matrix,
        "damping_fit_relative_error": md.fit_relative_error,
    }
    return _emit(args, payload, modes_text(md), files)


# -- abuse -----------------------------------------------------------------------------
def cmd_abuse(args: argparse.Namespace) -> int:
    from .abuse import abuse_text, run_repeated, write_abuse_plot
    from .scenario import load_scenario

    params = params_from_args(args, scenario_run=True, thermal=True)  # abuse always heats a clutch
    for name, v in (("--interval", args.interval), ("--event-duration", args.event_duration)):
        if not (math.isfinite(v) and v > 0):
            raise CommandError(f"{name} must be a finite number > 0")
    if args.events < 1:
        raise CommandError("--events must be >= 1")
    if args.start_temperature is not None and not math.isfinite(args.start_temperature):
        raise CommandError("--start-temperature must be finite")
    scenario = load_scenario(args.scenario).replace(duration_s=args.event_duration, record_interval_s=1e-3)
    integrator, step = integration_from_args(args)
    res = run_repeated(params, scenario, events=args.events, interval_s=args.interval, integrator=integrator,
                       step_s=step, start_c=args.start_temperature)
    d = out_dir(args)
    files = [str(write_abuse_plot(res, d))] if d is not None else []
    return _emit(args, res.as_dict(), abuse_text(res), files)


# -- study -----------------------------------------------------------------------------
def cmd_study(args: argparse.Namespace) -> int:
    from . import studies

    params = params_from_args(args, scenario_run=True)
    integrator, step = integration_from_args(args)
    cores = os.cpu_count() or 1
    if args.jobs is not None and args.jobs > MAX_WORKERS_PER_CORE * cores:
        raise CommandError(f"--jobs {args.jobs}: at most {MAX_WORKERS_PER_CORE * cores} worker processes on this "
                           f"machine's {cores} cores (each compiles and holds its own kernels)")
    run = dict(jobs=args.jobs, progress=not args.json, integrator=integrator, step_s=step)
    if integrator == "auto" and args.name in ("reserve", "absorber"):  # their outputs are not in fast's gate
        raise CommandError(f"study {args.name}: --integrator auto is not available here (rk4 or fast)")
    d = out_dir(args)
    if args.name == "absorber":
        from . import absorber_study

        result = absorber_study.run_absorber_study(params, **run)
        write, text = absorber_study.write_outputs, absorber_study.table_text(result)
    elif args.name == studies.CLUTCH_LAW:
        if any(o.split("=", 1)[0].strip() == "clutch.slip_torque_law" for o in args.set or []):
            raise CommandError("study clutch-law runs both clutch.slip_torque_law values itself: drop that --set")
        result = studies.run_clutch_law(params, **run)
        write, text = studies.write_clutch_law_outputs, studies.clutch_law_text(result)
    elif args.name == "abuse-events":
        from .abuse import abuse_study_text, run_abuse_study, write_abuse_study_outputs

        result = run_abuse_study(params, integrator=integrator, step_s=step)
        write, text = write_abuse_study_outputs, abuse_study_text(result)
    elif args.name == "reserve":
        from . import reserve_study

        result = reserve_study.run_reserve(params, **run)
        write, text = reserve_study.write_reserve_outputs, reserve_study.reserve_text(result)
    else:
        result = studies.run_study(args.name, params, **run)
        write, text = studies.write_outputs, studies.table_text(result)
    files = [str(f) for f in write(result, d)] if d is not None else []
    return _emit(args, result.as_dict(), text, files)


# -- validate --------------------------------------------------------------------------
def cmd_validate(args: argparse.Namespace) -> int:
    from .batch import simulate
    from .scenario import load_scenario
    from .validation import compare, load_measured, report_text

    params = params_from_args(args, scenario_run=True)
    measured = load_measured(args.measured)
    integrator, step = integration_from_args(args)
    d = out_dir(args)
    history = simulate(load_scenario(args.scenario), params, integrator=integrator, step_s=step)
    result = compare(history, measured)
    files = []
    if d is not None:
        from .plots import plot_validation

        files.append(str(plot_validation(history, measured, result, d)))
    payload = {"integrator": history.integrator, "step_s": history.step_s, **result.as_dict()}
    return _emit(args, payload, f"integrator {history.integrator}, step {history.step_s:g} s\n" + report_text(result),
                 files)


# -- sweep -----------------------------------------------------------------------------
def cmd_sweep(args: argparse.Namespace) -> int:
    import signal

    from .params import parse_override
    from .sweep import load_spec
    from .sweep import report as R
    from .sweep.run import SweepError, SweepInterrupted, run_sweep
    from .sweep.store import StoreError

    overrides = dict(parse_override(s) for s in args.set or [])
    spec = load_spec(args.spec, extra_overrides=overrides, params_file=args.params)
    if args.workers is not None and args.workers < 1:
        raise CommandError("--workers must be >= 1")
    cores = os.cpu_count() or 1
    if args.workers is not None and args.workers > MAX_WORKERS_PER_CORE * cores:
        # each local worker is a process with its own compiled kernels (244 MB max RSS measured
        # for one that imported dask and ran both integrators): 1000 of them
        # would take the machine down long before the sweep ran
        raise CommandError(f"--workers {args.workers}: at most {MAX_WORKERS_PER_CORE * cores} local workers on this "
                           f"machine's {cores} cores; for more, start a cluster and give --scheduler")
    if args.chunk_size is not None and args.chunk_size < 1:
        raise CommandError("--chunk-size must be >= 1")
    if args.scheduler and args.workers:
        raise CommandError("--workers sizes the local cluster; an existing cluster (--scheduler) has its own")
    for name, value in (("--timeout", args.timeout), ("--max-hours", args.max_hours)):
        if not (math.isfinite(value) and value > 0):
            raise CommandError(f"{name} must be a positive number, got {value:g}")
    out = args.out or f"out/sweep_{spec.name}"

    from .stoprequest import StopRequest

    stop = StopRequest()  # set by the signal handler: no lock (sim_core.stoprequest)

    def on_signal(signum, frame):
        # SIGTERM and Ctrl-C stop the sweep between two waits of the driver (cluster closed,
        # rows kept); a second one interrupts at once
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        outcome = run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                            chunk_size=args.chunk_size, progress=not args.json, extra_overrides=overrides,
                            connect_timeout_s=args.timeout, stop=stop, max_hours=args.max_hours)
    except SweepInterrupted as exc:
        print(f"driveline sweep: {exc}", file=sys.stderr)
        return 130
    except (SweepError, StoreError) as exc:
        raise CommandError(str(exc)) from None
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    for name in outcome.damaged_parts:
        if name == "design.parquet":
            print(f"driveline sweep: design.parquet was corrupted or missing (not the design the spec draws): "
                  f"moved to {outcome.out_dir / 'damaged'}, written again from the spec", file=sys.stderr)
            continue
        print(f"driveline sweep: rows/{name} was damaged (its checksum did not match): moved to "
              f"{outcome.out_dir / 'damaged'}, its variants ran again", file=sys.stderr)
    try:
        data = R.load(out)
    except StoreError as exc:
        raise CommandError(str(exc)) from None
    summ = R.summary(data)
    sens = R.sensitivity(data)
    files = [str(outcome.out_dir / "results.parquet")] if outcome.complete else []
    if not args.no_plots and len(data.variant):
        try:
            files += [str(f) for f in R.write_plots(data, sens, outcome.out_dir)]
        except OSError as exc:
            raise CommandError(f"cannot write the plots into {outcome.out_dir}: {exc.strerror or exc} (the rows "
                               f"are kept; --no-plots skips them)") from None
    payload = {"sweep": spec.name, "spec": spec.source, "model": spec.model, "integrator": spec.integrator,
               "method": spec.design.method, "inputs": {p.key: p.describe() for p in spec.parameters},
               "outputs": list(spec.outputs), **outcome.as_dict(), "rows": len(data.variant),
               "failed_variants": [{"variant": v, "error": e} for v, e in data.errors],
               "integrators": data.integrators, "integrator_notes": len(data.integrator_notes),
               "summary": summ, "sensitivity": sens}
    text = _sweep_text(spec, outcome, data, summ, sens)
    rc = _emit(args, payload, text, files)
    if not outcome.complete:
        print(f"driveline sweep: {len(outcome.failed_chunks)} chunks could not run "
              f"({'; '.join(outcome.failed_chunks[:3])}); --resume retries them", file=sys.stderr)
        return 1
    return rc


def _sweep_text(spec, outcome, data, summ, sens) -> str:
    from .sweep import report as R

    where = "local cluster" if outcome.scheduler == "local" else f"scheduler {outcome.scheduler}"
    scen = "" if spec.model != "driveline" else f", scenario {spec.load_scenario().name} " \
        f"({spec.load_scenario().duration_s:g} s)"
    lines = [f"sweep {spec.name}: {spec.design.method} design, {len(spec.parameters)} inputs, {outcome.size} variants, "
             f"model {spec.model} ({spec.integrator}){scen}"]
    lines += [f"  {p.key}: {p.describe()}" for p in spec.parameters]
    if outcome.ran:
        lines.append(f"ran {outcome.ran} variants on {outcome.workers} worker{'s' if outcome.workers != 1 else ''} ({where}) in {outcome.run_wall_s:.1f} s "
                     f"({outcome.variants_per_s:.2f} variants/s, chunks of {outcome.chunk_size}); "
                     f"{outcome.wall_s:.1f} s with the cluster's start")
    if outcome.done_before:
        lines.append(f"resumed: {outcome.done_before} rows were already in {outcome.out_dir}")
    lines.append(f"rows: {len(data.variant)} of {outcome.size} in {outcome.out_dir}")
    if R.integrators_text(data):
        lines.append(R.integrators_text(data))
    if data.errors:
        lines.append(f"{len(data.errors)} variants failed to simulate (their outputs are NaN), e.g. "
                     f"#{data.errors[0][0]}: {data.errors[0][1][:160]}")
    lines += ["", R.summary_text(data, summ)]
    if sens is not None:
        lines += ["", R.sensitivity_text(data, sens)]
    return "\n".join(lines)


# -- durability --------------------------------------------------------------------------
def cmd_durability(args: argparse.Namespace) -> int:
    from .durability import duty_text, evaluate_duty_cycle, load_duty_cycle, plot_duty

    params = params_from_args(args, scenario_run=True)
    duty = load_duty_cycle(args.duty)
    d = out_dir(args)
    res = evaluate_duty_cycle(duty, params)
    files = [str(plot_duty(res, d))] if d is not None else []
    return _emit(args, res.as_dict(), duty_text(res), files)

# -- calibrate -------------------------------------------------------------------------
def cmd_calibrate(args: argparse.Namespace) -> int:
    import sys

    from .calibration import FitError, TraceObjective, fit, parse_fit_keys, plot_fit, table_text, write_params
    from .scenario import load_scenario
    from .validation import load_measured

    params = params_from_args(args, scenario_run=True)
    measured = load_measured(args.measured)
    scenario = load_scenario(args.scenario)
    if args.max_evaluations < 1:
        raise CommandError("--max-evaluations must be >= 1")
    keys_in = [k.strip() for item in args.fit for k in item.split(",") if k.strip()]
    d = out_dir(args)
    progress = None if args.json else (lambda line: print(line, file=sys.stderr, flush=True))
    try:
        keys = parse_fit_keys(params, keys_in, args.bounds)
        if progress:
            progress(f"fitting {', '.join(k.key for k in keys)} to {measured.source} "
                     f"({measured.time_s.size} samples), start: {params.source}")
        result = fit(params, keys, TraceObjective(measured), scenario, max_evaluations=args.max_evaluations,
                     progress=progress)
    except FitError as exc:
        raise CommandError(str(exc)) from None
    assert d is not None
    note = [f"fitted by `driveline calibrate {measured.source} --fit {','.join(keys_in)}` "
            f"(scenario {scenario.name})", f"start: {params.source}"]
    note += [f"{v.key}: {v.start:.6g} -> {v.value:.6g} +- {v.sigma:.3g}" for v in result.values]
    files = [str(write_params(result, d / "fitted_params.yaml", "\n".join(note))),
             str(plot_fit(result, measured, d))]
    text = table_text(result) + f"\n\nuse the fitted set with: --params {files[0]}"
    return _emit(args, result.as_dict(), text, files)
