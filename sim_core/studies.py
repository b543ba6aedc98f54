"""The study's parametric families, each one scenario family run against the nominal.

A study is data: a list of variants, each a label, the swept value, parameter
overrides and scenario changes. Variants run in parallel worker processes.
"""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from .params import VehicleModel
from .simulator import check_step_s


@dataclass(frozen=True)
class Variant:
    label: str
    value: float
    overrides: dict[str, Any] = field(default_factory=dict)  # dotted parameter keys
    scenario: dict[str, Any] = field(default_factory=dict)  # Scenario field changes
    nominal: bool = False


@dataclass(frozen=True)
class Study:
    name: str
    title: str
    quantity: str  # what is swept, with unit
    variants: tuple[Variant, ...]


def _studies(m: VehicleModel) -> dict[str, Study]:
    c = m.clutch
    r_nom = m.clutch_effective_radius_m
    return {
        "friction-gradient": Study("friction-gradient", "mu_k gradient with slip speed", "d(mu_k)/dVs [s/m]", (
            Variant("constant", 0.0, {"clutch.mu_kinetic_gradient_s_per_m": 0.0}, nominal=True),
            Variant("positive", 0.005, {"clutch.mu_kinetic_gradient_s_per_m": 0.005}),
            Variant("negative", -0.005, {"clutch.mu_kinetic_gradient_s_per_m": -0.005}),
        )),
        "radius": Study("radius", "clutch effective radius", "effective radius [m]", (
            Variant("0.09 m", 0.09, {"clutch.effective_radius_m": 0.09}),
            Variant(f"nominal {r_nom:.4f} m", r_nom, {}, nominal=True),
            Variant("0.10 m", 0.10, {"clutch.effective_radius_m": 0.10}),
        )),
        "ramp": Study("ramp", "clamp-load ramp duration", "ramp [s]", (
            Variant("0.05 s", 0.05, scenario={"clamp_ramp_s": 0.05}),
            Variant("0.1 s (nominal)", 0.1, scenario={"clamp_ramp_s": 0.1}, nominal=True),
            Variant("0.2 s", 0.2, scenario={"clamp_ramp_s": 0.2}),
        )),
        "mu-kinetic": Study("mu-kinetic", "kinetic friction coefficient", "mu_k [-]", (
            Variant("0.25", 0.25, {"clutch.mu_kinetic": 0.25}),
            Variant("0.27 (nominal)", c.mu_kinetic, {}, nominal=True),
            Variant("0.30", 0.30, {"clutch.mu_kinetic": 0.30}),
        )),
        "mu-static": Study("mu-static", "static friction coefficient", "mu_s [-]", (
            Variant(f"{c.mu_static - 0.03:.2f}", c.mu_static - 0.03, {"clutch.mu_static": round(c.mu_static - 0.03, 4)}),
            Variant(f"{c.mu_static:.2f} (nominal)", c.mu_static, {}, nominal=True),
            Variant(f"{c.mu_static + 0.03:.2f}", c.mu_static + 0.03, {"clutch.mu_static": round(c.mu_static + 0.03, 4)}),
        )),
    }


STUDIES = ("friction-gradient", "radius", "ramp", "mu-kinetic", "mu-static")


def get_study(name: str, m: VehicleModel) -> Study:
    table = _studies(m)
    if name not in table:
        raise KeyError(f"no study {name!r}; have: {', '.join(STUDIES)}")
    return table[name]


@dataclass(frozen=True)
class VariantResult:
    variant: Variant
    peak_nm: tuple[float, float]  # LH, RH (signed, largest magnitude)
    peak_time_s: tuple[float, float]
    lockup_time_s: float | None
    t: np.ndarray  # 1 ms samples for the overlay plot
    lh_nm: np.ndarray
    rh_nm: np.ndarray
    clutch_rise_time_s: float | None = None  # t_c: the clutch torque stops rising (sim_core.reserve)
    clutch_hold_torque_nm: float = float("nan")  # what the clutch carries from t_c on
    clutch_slip_energy_j: float = float("nan")
    # elements that book their damper's energy apart (the absorbers): energy taken over the
    # run and by the LH peak, largest |deflection|
    own_loss_j: dict[str, float] = field(default_factory=dict)
    own_loss_to_peak_j: dict[str, float] = field(default_factory=dict)
    own_stroke_rad: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class StudyResult:
    study: Study
    results: tuple[VariantResult, ...]
    integrator: str = "rk4"
    step_s: float = 1e-5

    @property
    def nominal(self) -> VariantResult:
        return next(r for r in self.results if r.variant.nominal)

    def as_dict(self) -> dict:
        nom = self.nominal
        rows = []
        for r in self.results:
            rows.append({
                "label": r.variant.label,
                "value": r.variant.value,
                "nominal": r.variant.nominal,
                "peak_torque_nm": {"lh": r.peak_nm[0], "rh": r.peak_nm[1]},
                "delta_nm": {"lh": r.peak_nm[0] - nom.peak_nm[0], "rh": r.peak_nm[1] - nom.peak_nm[1]},
                "peak_time_s": {"lh": r.peak_time_s[0], "rh": r.peak_time_s[1]},
                "delta_peak_time_s": {"lh": r.peak_time_s[0] - nom.peak_time_s[0],
                                      "rh": r.peak_time_s[1] - nom.peak_time_s[1]},
                "clutch_lockup_time_s": r.lockup_time_s,
                "clutch_rise_time_s": r.clutch_rise_time_s,
                "clutch_slip_energy_j": r.clutch_slip_energy_j,
            })
        return {"study": self.study.name, "title": self.study.title, "quantity": self.study.quantity,
                "integrator": self.integrator, "step_s": self.step_s, "rows": rows}


Work = tuple  # (parameters, variant, scenario name, integrator, step_s or None)


def _scenario(args: Work):
    from .scenario import load_scenario

    _, variant, scenario_name, _, _ = args
    return load_scenario(scenario_name).replace(record_interval_s=1e-3, **variant.scenario)


def _case(args: Work):
    """The parameter set and scenario of one work item."""
    params, variant = args[0], args[1]
    return (params.replace(variant.overrides) if variant.overrides else params), _scenario(args)


def _result(variant: Variant, h, ramp_start_s: float) -> VariantResult:
    from .reserve import clutch_torque_rise_time_s
    from .sweep.evaluate import clutch_slip_energy_j

    lh, rh = h.peak("driveshaft_lh"), h.peak("driveshaft_rh")
    t_c = clutch_torque_rise_time_s(h, ramp_start_s)
    hold = float("nan") if t_c is None else float(np.interp(ramp_start_s + t_c, h.t, np.abs(h.channel("clutch_torque_nm"))))
    own = [e.name for e in h.driveline.couplings if e.own_loss]
    eb = h.energy_balance() if own else {}
    to_peak = {n: float(np.interp(lh.time_s, h.t, h.channel(f"energy_{n}_j")) - h.channel(f"energy_{n}_j")[0])
               for n in own}
    return VariantResult(variant, (lh.torque_nm, rh.torque_nm), (lh.time_s, rh.time_s), h.lockup_time_s,
                         h.t.copy(), h.torque("driveshaft_lh").copy(), h.torque("driveshaft_rh").copy(),
                         t_c, hold, clutch_slip_energy_j(h), {n: eb[f"{n}_loss_j"] for n in own}, to_peak,
                         {n: float(np.max(np.abs(h.deflection(n)))) for n in own})


def _run_variant(args: Work) -> VariantResult:
    from .batch import simulate

    p, sc = _case(args)
    return _result(args[1], simulate(sc, p, integrator=args[3], step_s=args[4]), sc.pedal_release_s)


def _run_unit(unit: list[Work]) -> list[VariantResult]:
    """One work item on its own, or several (RK4, one timing) in one lock-step call."""
    if len(unit) == 1:
        return [_run_variant(unit[0])]
    from .vector import simulate_many

    cases = [_case(w) for w in unit]
    out = []
    for w, c, h in zip(unit, cases, simulate_many([c[1] for c in cases], [c[0] for c in cases], step_s=unit[0][4])):
        if isinstance(h, Exception):
            raise h  # as the single run would
        out.append(_result(w[1], h, c[1].pedal_release_s))
    return out


def _units(work: list[Work], jobs: int) -> list[list[int]]:
    """Work item indices, grouped: RK4 items of one timing in lock-step blocks (at most NV,
    at least MIN_LOCK_STEP each, one per worker where there are enough), the rest alone."""
    from .vector import MIN_LOCK_STEP, NV, timing

    groups: dict[tuple, list[int]] = {}
    units = []
    for i, w in enumerate(work):
        if w[3] == "rk4":
            groups.setdefault((w[4], timing(_scenario(w))), []).append(i)
        else:
            units.append([i])
    for idx in groups.values():
        if len(idx) < MIN_LOCK_STEP:
            units += [[i] for i in idx]
            continue
        n_blocks = max(-(-len(idx) // NV), min(jobs, len(idx) // MIN_LOCK_STEP))
        size = -(-len(idx) // n_blocks)
        units += [idx[k:k + size] for k in range(0, len(idx), size)]
    return units


def _check_work(work: list[Work]) -> None:
    """Refuse before any run starts what a run would refuse (one line, no progress bar)."""
    from .params import ParameterError

    for params, variant, _, integrator, step_s in work:
        check_step_s(step_s, integrator)
        if integrator == "fast" and params.tyre_road is not None:
            raise ParameterError(f"{params.source}: the fast integrator has no tyre-road slip model (the parameter "
                                 f"set has a tyre_road section): use --integrator rk4")


def _run_all(work: list[Work], jobs: int | None, progress: bool,
             desc: str, lock_step: bool = True) -> list[VariantResult]:
    """Run every (parameters, variant, scenario) item, in parallel worker processes.
    ``lock_step`` False: every item on its own (variants of many driveline topologies,
    each of which would compile a block kernel of its own for a few runs)."""
    _check_work(work)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(work)))
    from .progress import progress_bar

    bar = progress_bar(len(work), desc, "run", enabled=progress)
    results: list[VariantResult | None] = [None] * len(work)
    units = _units(work, jobs) if lock_step else [[i] for i in range(len(work))]
    jobs = min(jobs, len(units))
    if jobs == 1:
        for unit in units:
            for i, r in zip(unit, _run_unit([work[i] for i in unit])):
                results[i] = r
            bar.update(len(unit))
    else:
        # spawn: workers start clean (no forked BLAS/numba threads) and load the numba cache
        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(_run_unit, [work[i] for i in unit]): unit for unit in units}
            from concurrent.futures import as_completed

            for fut in as_completed(futures):
                for i, r in zip(futures[fut], fut.result()):
                    results[i] = r
                bar.update(len(futures[fut]))
    bar.close()
    return [r for r in results if r is not None]


def run_study(name: str, params: VehicleModel, *, jobs: int | None = None, progress: bool = True,
              scenario: str = "snap_start", integrator: str = "rk4", step_s: float | None = None) -> StudyResult:
    study = get_study(name, params)
    work = [(params, v, scenario, integrator, step_s) for v in study.variants]
    return StudyResult(study, tuple(_run_all(work, jobs, progress, f"study {name}")), integrator,
                       check_step_s(step_s, integrator))


# -- the clutch-law comparison: every study's variants under both slip-torque laws --------
CLUTCH_LAW = "clutch-law"


@dataclass(frozen=True)
class ClutchLawResult:
    laws: tuple[str, ...]
    by_law: dict[str, tuple[StudyResult, ...]]  # law -> one result per study, STUDIES order

    def as_dict(self) -> dict:
        return {"study": CLUTCH_LAW, "title": "every study under both clutch slip-torque laws",
                "laws": list(self.laws),
                "studies": {name: {law: self.by_law[law][i].as_dict() for law in self.laws}
                            for i, name in enumerate(STUDIES)}}


def run_clutch_law(params: VehicleModel, *, jobs: int | None = None, progress: bool = True,
                   scenario: str = "snap_start", integrator: str = "rk4",
                   step_s: float | None = None) -> ClutchLawResult:
    """Each of the five studies run under each slip-torque law (one worker pool for all)."""
    from .params import SLIP_TORQUE_LAWS

    laws = tuple(SLIP_TORQUE_LAWS)
    plan = []  # (law, study) in output order
    work = []
    for law in laws:
        p = params.replace({"clutch.slip_torque_law": law})
        for name in STUDIES:
            study = get_study(name, params)
            plan.append((law, study))
            work += [(p, v, scenario, integrator, step_s) for v in study.variants]
    flat = iter(_run_all(work, jobs, progress, f"study {CLUTCH_LAW}"))
    by_law: dict[str, list[StudyResult]] = {law: [] for law in laws}
    for law, study in plan:
        by_law[law].append(StudyResult(study, tuple(next(flat) for _ in study.variants), integrator,
                                       check_step_s(step_s, integrator)))
    return ClutchLawResult(laws, {law: tuple(v) for law, v in by_law.items()})


_HEAD = (f"{'LH peak [N m]':>14} {'dLH':>8} {'dt LH [ms]':>10} "
         f"{'RH peak [N m]':>14} {'dRH':>8} {'dt RH [ms]':>10} {'lock-up [s]':>11} {'t_c [s]':>8}")


def _row_text(r: dict) -> str:
    lock = r["clutch_lockup_time_s"]
    return (f"{r['peak_torque_nm']['lh']:>14.1f} {r['delta_nm']['lh']:>+8.1f} {r['delta_peak_time_s']['lh'] * 1e3:>+10.1f} "
            f"{r['peak_torque_nm']['rh']:>14.1f} {r['delta_nm']['rh']:>+8.1f} {r['delta_peak_time_s']['rh'] * 1e3:>+10.1f} "
            f"{('%.3f' % lock) if lock is not None else 'never':>11} {_opt(r['clutch_rise_time_s'], '.4f'):>8}")


def _opt(v, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def table_text(res: StudyResult) -> str:
    """One study: peak, change from nominal and peak-time shift per variant."""
    d = res.as_dict()
    head = f"{'variant':<22} {_HEAD}"
    rows = [f"study {res.study.name}: {res.study.title} ({res.study.quantity}); integrator {res.integrator}, "
            f"step {res.step_s:g} s", head, "-" * len(head)]
    rows += [f"{r['label']:<22} {_row_text(r)}" for r in d["rows"]]
    return "\n".join(rows)


def clutch_law_text(res: ClutchLawResult) -> str:
    """Every study, each variant under each law (changes against that law's nominal)."""
    lw = max(len(law) for law in res.laws)
    head = f"{'variant':<22} {'law':<{lw}} {_HEAD}"
    first = res.by_law[res.laws[0]][0]
    out = [f"study {CLUTCH_LAW}: every study under both clutch slip-torque laws "
           f"(d = change from the nominal of the same law); integrator {first.integrator}, step {first.step_s:g} s"]
    for i, name in enumerate(STUDIES):
        study = res.by_law[res.laws[0]][i].study
        out += ["", f"{name}: {study.title} ({study.quantity})", head, "-" * len(head)]
        tables = {law: res.by_law[law][i].as_dict()["rows"] for law in res.laws}
        for j, v in enumerate(study.variants):
            for k, law in enumerate(res.laws):
                out.append(f"{v.label if k == 0 else '':<22} {law:<{lw}} {_row_text(tables[law][j])}")
        spread = ", ".join(
            f"{law} {np.ptp([r['peak_torque_nm']['lh'] for r in tables[law]]):.0f}" for law in res.laws)
        out.append(f"LH peak spread over the variants [N m]: {spread}")
    return "\n".join(out)


_CSV_COLUMNS = ["label", "value", "lh_peak_nm", "lh_delta_nm", "lh_peak_time_s", "lh_delta_peak_time_s",
                "rh_peak_nm", "rh_delta_nm", "rh_peak_time_s", "rh_delta_peak_time_s", "clutch_lockup_time_s",
                "integrator", "step_s", "clutch_rise_time_s", "clutch_slip_energy_j"]


def _csv_row(r: dict, d: dict) -> list:
    return [r["label"], r["value"], r["peak_torque_nm"]["lh"], r["delta_nm"]["lh"], r["peak_time_s"]["lh"],
            r["delta_peak_time_s"]["lh"], r["peak_torque_nm"]["rh"], r["delta_nm"]["rh"], r["peak_time_s"]["rh"],
            r["delta_peak_time_s"]["rh"], r["clutch_lockup_time_s"], d["integrator"], d["step_s"],
            r["clutch_rise_time_s"], r["clutch_slip_energy_j"]]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_outputs(res: StudyResult, out: Path) -> list[Path]:
    """Overlay plot (LH and RH driveshaft torque of every variant) and the table as CSV."""
    import csv

    plt = _pyplot()
    out = Path(out)
    fig, ax = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for r in res.results:
        ls = "-" if r.variant.nominal else "--"
        ax[0].plot(r.t, r.lh_nm, ls, label=r.variant.label)
        ax[1].plot(r.t, r.rh_nm, ls, label=r.variant.label)
    ax[0].set_ylabel("LH driveshaft [N m]")
    ax[1].set_ylabel("RH driveshaft [N m]")
    ax[1].set_xlabel("time [s]")
    ax[1].set_xlim(0, 1.5)
    ax[0].set_title(f"Study: {res.study.title}")
    ax[0].legend(loc="best")
    fig.tight_layout()
    png = out / f"study_{res.study.name}.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    table = out / f"study_{res.study.name}.csv"
    with table.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(_CSV_COLUMNS)
        d = res.as_dict()
        w.writerows(_csv_row(r, d) for r in d["rows"])
    return [png, table]


def write_clutch_law_outputs(res: ClutchLawResult, out: Path) -> list[Path]:
    """One overlay row per study (LH | RH), variants in colour, law by line style; CSV table."""
    import csv

    plt = _pyplot()
    out = Path(out)
    styles = dict(zip(res.laws, ("-", "--", ":")))
    fig, ax = plt.subplots(len(STUDIES), 2, figsize=(12, 3.0 * len(STUDIES)), sharex=True)
    for i, name in enumerate(STUDIES):
        for law in res.laws:
            sr = res.by_law[law][i]
            for j, r in enumerate(sr.results):
                label = f"{r.variant.label}, {law}"
                ax[i, 0].plot(r.t, r.lh_nm, styles[law], color=f"C{j}", lw=1.1, label=label)
                ax[i, 1].plot(r.t, r.rh_nm, styles[law], color=f"C{j}", lw=1.1)
        ax[i, 0].set_ylabel(f"{name}\nLH [N m]")
        ax[i, 1].set_ylabel("RH [N m]")
        ax[i, 0].legend(loc="upper right", fontsize=7)
    for a in ax[-1]:
        a.set_xlabel("time [s]")
        a.set_xlim(0, 1.5)
    ax[0, 0].set_title("LH driveshaft torque (solid: engine_limited, dashed: capacity)")
    ax[0, 1].set_title("RH driveshaft torque")
    fig.tight_layout()
    png = out / f"study_{CLUTCH_LAW}.png"
    fig.savefig(png, dpi=100)
    plt.close(fig)
    table = out / f"study_{CLUTCH_LAW}.csv"
    d = res.as_dict()
    with table.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["study", "law"] + _CSV_COLUMNS)
        for name in STUDIES:
            for law in res.laws:
                sd = d["studies"][name][law]
                w.writerows([name, law] + _csv_row(r, sd) for r in sd["rows"])
    return [png, table]
