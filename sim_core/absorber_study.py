"""`driveline study absorber`: palliative absorbers on the snap-start, the study's own
future work ("auxiliary components fitted in the drivetrain to act as sinks for the
excess of energy").

Each variant attaches one absorber (parameter section ``absorbers``, sim_core.params) to
an inertia of the driveline and runs the snap-start (studies' worker pool, each run on
its own: every location is a driveline topology of its own). The absorbers are sized
against the mode the snap-start rings in (the free system's third natural frequency,
5.24 Hz for the reference vehicle: the wheel branches against the driveline):

* inertia ratio mu = J_a / m_host, m_host = 1 / phi_host^2 the modal inertia of that mode
  at the host inertia (phi mass-normalised): the same mu costs far more inertia where the
  mode moves little (a wheel hub) than where it moves much (the gearbox input shaft,
  behind the gear ratios);
* tuning f_a / f_mode, f_a = sqrt(k / J_a) / 2 pi; Den Hartog's optimum for a tuned
  absorber on an undamped mode, f_a / f_mode = 1 / (1 + mu) and damping ratio
  zeta = sqrt(3 mu / (8 (1 + mu)^3)), unless given (detuned: 0.8 and 1.2 of the mode);
* a nonlinear energy sink (cubic spring, no linear part) of the same inertia and damper,
  its cubic stiffness set so that at the stroke the tuned absorber reached it has the
  tuned absorber's secant stiffness;
* the control: the absorber's inertia bolted rigidly to its host (no spring): what the
  added inertia does by itself.

Reported per variant: LH/RH peak and its change from no absorber, the ringing after the
peak (RMS of each driveshaft torque over the second after its peak, about its mean) and
its change, the energy the absorber's damper takes over the run and by the time of the LH
peak, its stroke (largest deflection against the host), its inertia and that inertia
against the host's own.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from functools import reduce
from pathlib import Path

import numpy as np

from . import studies
from .params import ParameterError, VehicleModel

LOCATIONS = ("J3", "J7", "J9L")  # gearbox input shaft, differential, wheel hub LH
RATIOS = (0.02, 0.05, 0.1, 0.2)
DETUNED = (0.8, 1.2)  # f_a / f_mode, tried at DETUNE_AT with mu DETUNE_MU
DETUNE_AT, DETUNE_MU = "J7", 0.05
NES_AT = "J7"  # the energy sinks: matched to the Den Hartog absorbers there
RIGID_MU = 0.1  # the rigid control at each location: the inertia of the mu = 0.1 absorber
# the parameter holding each location's own inertia (the rigid control adds to it)
HOST_KEYS = {"J3": "gearbox.input_shaft_inertia_kg_m2", "J7": "final_drive.differential_inertia_kg_m2",
             "J9L": "left.hub_inertia_kg_m2"}
TARGET_MODE = 2  # the free system's third mode (0: rigid body)
NAME = "absorber"  # the absorber's name in the parameter set (its element, energy_absorber_j)
RINGING_S = 1.0


@dataclass(frozen=True)
class Design:
    """One variant: an absorber (tuned | nes_cubic), its inertia bolted on (rigid), or none."""

    label: str
    kind: str  # none | tuned | nes_cubic | rigid
    at: str
    mu: float
    tuning: float  # f_a / f_mode (tuned); nan otherwise
    inertia_kg_m2: float
    stiffness_nm_per_rad: float = 0.0
    cubic_stiffness_nm_per_rad3: float = 0.0
    damping_nm_s_per_rad: float = 0.0
    den_hartog: bool = False  # tuned and damped to Den Hartog's optimum

    def variant(self, m: VehicleModel) -> studies.Variant:
        if self.kind == "none":
            return studies.Variant(self.label, 0.0, nominal=True)
        if self.kind == "rigid":
            key = HOST_KEYS[self.at]
            own = reduce(getattr, key.split("."), m)
            return studies.Variant(self.label, self.mu, {key: own + self.inertia_kg_m2})
        entry = {"kind": self.kind, "at": self.at, "inertia_kg_m2": self.inertia_kg_m2,
                 "damping_nm_s_per_rad": self.damping_nm_s_per_rad}
        if self.kind == "tuned":
            entry["stiffness_nm_per_rad"] = self.stiffness_nm_per_rad
        else:
            entry["cubic_stiffness_nm_per_rad3"] = self.cubic_stiffness_nm_per_rad3
        return studies.Variant(self.label, self.mu, {"absorbers": {NAME: entry}})

    @property
    def frequency_hz(self) -> float:
        return math.sqrt(self.stiffness_nm_per_rad / self.inertia_kg_m2) / (2 * math.pi) if self.kind == "tuned" \
            else math.nan


def target_mode(m: VehicleModel) -> tuple[float, dict[str, float], dict[str, float]]:
    """(frequency [Hz], modal inertia at each inertia, each inertia's own [kg m^2]) of the
    mode the absorbers aim at."""
    from .linear import modes

    md = modes(m)
    phi = md.mode_shapes[:, TARGET_MODE]
    own = dict(zip(md.dof_names, np.diag(md.mass_matrix)))
    return (float(md.natural_frequencies_hz[TARGET_MODE]),
            {n: 1.0 / max(p * p, 1e-300) for n, p in zip(md.dof_names, phi)}, own)


def tuned(at: str, mu: float, f_mode: float, m_host: float, tuning: float | None = None,
          zeta: float | None = None, label: str | None = None) -> Design:
    """A tuned absorber of inertia ratio mu at ``at`` (Den Hartog's tuning and damping unless given)."""
    f = (1.0 / (1.0 + mu) if tuning is None else tuning) * f_mode
    z = math.sqrt(3.0 * mu / (8.0 * (1.0 + mu) ** 3)) if zeta is None else zeta
    ja = mu * m_host
    w = 2.0 * math.pi * f
    return Design(label or f"tuned at {at}, mu {mu:g}", "tuned", at, mu, f / f_mode, ja, ja * w * w, 0.0,
                  2.0 * z * ja * w, tuning is None and zeta is None)


def designs(m: VehicleModel) -> list[Design]:
    """No absorber; Den Hartog absorbers at every location and ratio; two detuned ones;
    the rigid controls."""
    f_mode, m_eff, _ = target_mode(m)
    out = [Design("no absorber", "none", "-", 0.0, math.nan, 0.0)]
    for at in LOCATIONS:
        out += [tuned(at, mu, f_mode, m_eff[at]) for mu in RATIOS]
    for tune in DETUNED:
        out.append(tuned(DETUNE_AT, DETUNE_MU, f_mode, m_eff[DETUNE_AT], tuning=tune,
                         label=f"tuned at {DETUNE_AT}, mu {DETUNE_MU:g}, f_a/f {tune:g}"))
    out += [Design(f"rigid at {at}, as mu {RIGID_MU:g}", "rigid", at, RIGID_MU, math.nan, RIGID_MU * m_eff[at])
            for at in LOCATIONS]
    return out


def nes_like(t: Design, stroke_rad: float) -> Design:
    """The nonlinear energy sink of the tuned absorber's inertia and damper whose cubic
    spring has the tuned one's secant stiffness at ``stroke_rad``."""
    k3 = t.stiffness_nm_per_rad / max(stroke_rad * stroke_rad, 1e-12)
    return Design(f"NES at {t.at}, mu {t.mu:g}", "nes_cubic", t.at, t.mu, math.nan, t.inertia_kg_m2, 0.0, k3,
                  t.damping_nm_s_per_rad)


def _ringing_nm(t: np.ndarray, tq: np.ndarray, t_peak: float) -> float:
    sel = (t >= t_peak) & (t <= t_peak + RINGING_S)
    x = tq[sel]
    return float(np.sqrt(np.mean((x - x.mean()) ** 2))) if x.size else math.nan


@dataclass(frozen=True)
class AbsorberStudy:
    f_mode_hz: float
    own_inertia_kg_m2: dict  # each host's own inertia
    designs: tuple[Design, ...]
    runs: tuple[studies.VariantResult, ...]
    integrator: str
    step_s: float

    @property
    def nominal(self) -> studies.VariantResult:
        return self.runs[0]

    def rows(self) -> list[dict]:
        nom = self.nominal
        ring0 = [_ringing_nm(nom.t, tq, tp) for tq, tp in ((nom.lh_nm, nom.peak_time_s[0]),
                                                            (nom.rh_nm, nom.peak_time_s[1]))]
        out = []
        for d, r in zip(self.designs, self.runs):
            ring = [_ringing_nm(r.t, tq, tp) for tq, tp in ((r.lh_nm, r.peak_time_s[0]), (r.rh_nm, r.peak_time_s[1]))]
            host = self.own_inertia_kg_m2.get(d.at, math.nan)
            out.append({
                "label": d.label, "kind": d.kind, "at": d.at, "inertia_ratio": d.mu, "inertia_kg_m2": d.inertia_kg_m2,
                "inertia_vs_host": d.inertia_kg_m2 / host if d.kind != "none" else 0.0,
                "tuning": d.tuning, "frequency_hz": d.frequency_hz, "stiffness_nm_per_rad": d.stiffness_nm_per_rad,
                "cubic_stiffness_nm_per_rad3": d.cubic_stiffness_nm_per_rad3,
                "damping_nm_s_per_rad": d.damping_nm_s_per_rad,
                "lh_peak_nm": r.peak_nm[0], "lh_change_pct": 100.0 * (abs(r.peak_nm[0] / nom.peak_nm[0]) - 1.0),
                "rh_peak_nm": r.peak_nm[1], "rh_change_pct": 100.0 * (abs(r.peak_nm[1] / nom.peak_nm[1]) - 1.0),
                "lh_peak_time_s": r.peak_time_s[0], "rh_peak_time_s": r.peak_time_s[1],
                "lh_ringing_nm": ring[0], "lh_ringing_change_pct": 100.0 * (ring[0] / ring0[0] - 1.0),
                "rh_ringing_nm": ring[1], "rh_ringing_change_pct": 100.0 * (ring[1] / ring0[1] - 1.0),
                "energy_taken_j": r.own_loss_j.get(NAME, 0.0),
                "energy_taken_by_lh_peak_j": r.own_loss_to_peak_j.get(NAME, 0.0),
                "stroke_deg": math.degrees(r.own_stroke_rad.get(NAME, 0.0)),
                "clutch_lockup_time_s": r.lockup_time_s,
            })
        return out

    def as_dict(self) -> dict:
        return {"study": "absorber", "target_mode_hz": self.f_mode_hz, "integrator": self.integrator,
                "step_s": self.step_s, "rows": self.rows()}


def run_absorber_study(params: VehicleModel, *, jobs: int | None = None, scenario: str = "snap_start",
                       integrator: str = "rk4", step_s: float | None = None, progress: bool = True) -> AbsorberStudy:
    """Every variant of :func:`designs`, then the nonlinear energy sinks matched to the
    tuned absorbers at NES_AT (their strokes known from the first pass)."""
    from .simulator import check_step_s

    if params.absorbers:
        raise ParameterError(f"{params.source}: study absorber attaches its own absorbers: the parameter set has "
                             f"an absorbers section already (remove it)")
    step = check_step_s(step_s, integrator)
    f_mode, _, own = target_mode(params)

    def run(ds: list[Design], what: str) -> list[studies.VariantResult]:
        work = [(params, d.variant(params), scenario, integrator, step_s) for d in ds]
        return studies._run_all(work, jobs, progress, f"study absorber: {what}", lock_step=False)

    first = designs(params)
    runs = run(first, "tuned absorbers")
    nes = [nes_like(d, r.own_stroke_rad[NAME]) for d, r in zip(first, runs) if d.den_hartog and d.at == NES_AT]
    if nes:  # none when no tuned design sits at NES_AT
        runs += run(nes, "energy sinks")
    return AbsorberStudy(f_mode, own, tuple(first + nes), tuple(runs), integrator, step)


_HEAD = (f"{'variant':<31} {'J_a [kg m2]':>11} {'J_a/J_host':>10} {'f_a [Hz]':>8} {'LH [N m]':>8} {'dLH %':>6} "
         f"{'RH [N m]':>8} {'dRH %':>6} {'ring LH %':>9} {'ring RH %':>9} {'energy [J]':>10} {'by peak':>7} "
         f"{'stroke [deg]':>12}")


def table_text(res: AbsorberStudy) -> str:
    def opt(v: float, fmt: str, width: int) -> str:
        return f"{v:>{width}{fmt}}" if not math.isnan(v) else f"{'-':>{width}}"

    lines = [f"study absorber: absorbers against the {res.f_mode_hz:.2f} Hz mode the snap-start rings in "
             f"(integrator {res.integrator}, step {res.step_s:g} s); mu = J_a / the mode's modal inertia at the host",
             _HEAD, "-" * len(_HEAD)]
    for r in res.rows():
        lines.append(f"{r['label']:<31} {r['inertia_kg_m2']:>11.4g} {r['inertia_vs_host']:>10.3g} "
                     f"{opt(r['frequency_hz'], '.2f', 8)} {r['lh_peak_nm']:>8.1f} {r['lh_change_pct']:>+6.2f} "
                     f"{r['rh_peak_nm']:>8.1f} {r['rh_change_pct']:>+6.2f} {r['lh_ringing_change_pct']:>+9.1f} "
                     f"{r['rh_ringing_change_pct']:>+9.1f} {r['energy_taken_j']:>10.2f} {r['energy_taken_by_lh_peak_j']:>7.2f} "
                     f"{r['stroke_deg']:>12.2f}")
    return "\n".join(lines)


def write_outputs(res: AbsorberStudy, out: Path) -> list[Path]:
    """The table as CSV; a plot: the LH torque with the best absorber at each location
    against none, and the peak and ringing changes over the inertia ratio per location."""
    out = Path(out)
    rows = res.rows()
    table = out / "study_absorber.csv"
    with table.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]) + ["target_mode_hz", "integrator", "step_s"])
        w.writeheader()
        w.writerows({**r, "target_mode_hz": res.f_mode_hz, "integrator": res.integrator, "step_s": res.step_s}
                    for r in rows)
    plt = studies._pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(13, 4.8))
    nom = res.nominal
    ax[0].plot(nom.t, nom.lh_nm, "k-", lw=1.4, label="no absorber")
    for at in LOCATIONS:
        best = min(((d, r) for d, r in zip(res.designs, res.runs) if d.at == at and d.kind == "tuned"),
                   key=lambda dr: abs(dr[1].peak_nm[0]), default=None)
        if best is not None:
            ax[0].plot(best[1].t, best[1].lh_nm, lw=1.0, label=best[0].label)
    ax[0].set_xlim(0, 1.5)
    ax[0].set_xlabel("time [s]")
    ax[0].set_ylabel("LH driveshaft torque [N m]")
    ax[0].legend(loc="best", fontsize=8)
    for i, at in enumerate(LOCATIONS):
        c = f"C{i}"
        rs = sorted((r for d, r in zip(res.designs, rows) if d.den_hartog and d.at == at),
                    key=lambda r: r["inertia_ratio"])
        mu = [r["inertia_ratio"] for r in rs]
        ax[1].plot(mu, [r["lh_change_pct"] for r in rs], "o-", color=c, label=f"LH peak, tuned at {at}")
        ax[1].plot(mu, [r["lh_ringing_change_pct"] for r in rs], "s--", color=c, label=f"LH ringing, tuned at {at}")
        for r in rows:
            if r["kind"] == "rigid" and r["at"] == at:
                ax[1].plot([r["inertia_ratio"]], [r["lh_change_pct"]], "x", color=c, ms=9, mew=2,
                           label=f"LH peak, rigid at {at}")
    ax[1].axhline(0, color="k", lw=0.6)
    ax[1].set_xlabel("inertia ratio mu (absorber / modal inertia at its host)")
    ax[1].set_ylabel("change from no absorber [%]")
    ax[1].legend(loc="best", fontsize=7, ncol=2)
    fig.suptitle(f"Tuned absorbers against the {res.f_mode_hz:.2f} Hz mode, snap-start "
                 f"({res.integrator}, step {res.step_s:g} s)")
    fig.tight_layout()
    png = out / "study_absorber.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return [png, table]
