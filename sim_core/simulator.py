"""The stepping API: one :class:`Simulator` that batch runs, the ROS node, the CAN
bridge and bag replay all drive.

    sim = Simulator(load_params(), InitialCondition(engine_speed_rpm=800))
    sim.set_inputs(clutch_pedal=1.0, throttle=0.2)
    out = sim.advance(0.001)          # many 10 us RK4 steps in compiled code
    out.driveshaft_torque_lh_nm

Simulated time is kept as an integer step count; :meth:`advance` carries the
fraction of a step that an interval leaves over into the next call, so a caller
pacing by a clock never drifts from it.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import codegen
from . import implicit as I
from .history import History, Peak, peak_of
from .layout import GEARS, N_Z, U_PEDAL, U_THROTTLE, Z_BREAKAWAY, Z_CLAMP, Z_DIVERGED, Z_LOCK_T, Z_NREC, Z_STUCK
from .params import ParameterError, VehicleModel, load_params
from .plant import RPM, build_plant, steady_throttle

STEP_S = 1e-5  # the reference fixed step (10 us), as the study
FAST_STEP_S = 5e-4  # the fast integrator's macro step (its output grid); sub-steps adapt inside
INTEGRATORS = ("rk4", "fast")
# work per call of a compiled kernel (the interpreter, and with it Ctrl-C and signal handlers,
# gets control back between calls): RK4 steps (~0.5 s on the reference machine, a 5 s run
# is one call), the fast integrator's sub-steps (more than a nominal run's 10 500)
RK4_CHUNK_STEPS = 1 << 21
FAST_CHUNK_SUBSTEPS = 1 << 16


# Steps each integrator is made for [s]. RK4: above ~60 us the reference driveline's damped
# modes leave its stability region; below 0.1 us a 5 s run takes tens of minutes. fast: its
# step is the output grid, which must resolve the 5 Hz ringing and the peak to ~1 ms.
STEP_LIMITS_S = {"rk4": (1e-7, 1e-4), "fast": (1e-5, 2e-3)}


def default_step_s(integrator: str) -> float:
    return FAST_STEP_S if integrator == "fast" else STEP_S


def check_step_s(step_s, integrator: str) -> float:
    """The step [s] to use (None = the integrator's default), or ValueError saying why not."""
    if step_s is None:
        return default_step_s(integrator)
    if isinstance(step_s, bool) or not isinstance(step_s, (int, float, np.floating, np.integer)):
        raise ValueError(f"step_s must be a number of seconds, got {step_s!r}")
    lo, hi = STEP_LIMITS_S[integrator]
    if not (math.isfinite(step_s) and lo <= step_s <= hi):
        raise ValueError(f"step {step_s!r} s is outside {lo:g} .. {hi:g} s, the range the {integrator} integrator "
                         f"is made for ({'stability and run time' if integrator == 'rk4' else 'its output grid must resolve the ringing and the peak'})")
    return float(step_s)


class FastRefused(ParameterError):
    """The fast integrator cannot run this driveline (RK4 can): a sweep's ``auto`` runs it
    under RK4 (``why``: the reason alone)."""


def fast_refusal_of(params: VehicleModel, description) -> tuple[str, str] | None:
    """Why the fast integrator cannot run a parameter set's driveline, as (the reason, its short
    form for a sweep row's note), or None: it can. The one check the Simulator and a sweep spec
    make (no tyre-road slip model; the topologies codegen.fast_refusal names)."""
    if params.tyre_road is not None:
        return ("the fast integrator has no tyre-road slip model (the parameter set has a tyre_road section)",
                "tyre-road slip (fast has no model of it)")
    why = codegen.fast_refusal(description)
    return None if why is None else (why, why)


class SimulationDiverged(RuntimeError):
    """The state became non-finite; the simulator refuses to go on until reset."""


RK4_LIMIT = 2.78  # fixed-step RK4 is stable for an undamped mode while omega * h < 2.78


def rk4_diverged(time_s: float, params: VehicleModel, gear: str, step_s: float) -> SimulationDiverged:
    """The error of an RK4 run whose state stopped being finite at ``time_s``."""
    return SimulationDiverged(f"simulation diverged at t = {time_s:.6f} s (the state became non-finite); "
                              f"{divergence_hint(params, gear, step_s)}")


def divergence_hint(params: VehicleModel, gear: str, step_s: float) -> str:
    """The likely cause of a divergence, for the error message: the fastest local
    oscillator (one coupling between its two inertias) against RK4's stability limit."""
    try:
        from .linear import linear_model

        lm = linear_model(params, gear)
        J = lm.inertia_kg_m2
        w = [math.sqrt(k * (1.0 / J[a] + (r * r / J[b] if b >= 0 else 0.0)))
             for (a, b), k, r in zip(lm.ends, lm.stiffness_nm_per_rad, lm.ratio)]
        i = int(np.argmax(w))
        wh = w[i] * step_s
    except Exception:  # noqa: BLE001 - a hint only; parameters may be extreme
        return "likely cause: a parameter far outside its physical range"
    from .linear import _linear_structure

    e = _linear_structure(params, gear).couplings[i]
    a, b = lm.names[lm.ends[i][0]], (lm.names[lm.ends[i][1]] if lm.ends[i][1] >= 0 else "the ground")
    fastest = (f"the fastest coupling is {e.name} between {a} and {b} "
               f"({w[i] / (2 * math.pi):.3g} Hz, omega*h = {wh:.3g})")
    try:  # the damped linear driveline: its fastest eigenvalue (over-damped modes count too)
        from .linear import modes

        c = modes(params, "first").element_damping_nm_s_per_rad
        G = lm.gradient
        Minv = np.diag(1.0 / J)
        n = J.size
        A = np.block([[np.zeros((n, n)), np.eye(n)],
                      [-Minv @ G.T @ np.diag(lm.stiffness_nm_per_rad) @ G, -Minv @ G.T @ np.diag(c) @ G]])
        lam_h = float(np.abs(np.linalg.eigvals(A)).max()) * step_s
    except Exception:  # noqa: BLE001
        lam_h = 0.0
    if lam_h >= RK4_LIMIT and wh < RK4_LIMIT:
        return (f"likely cause: the {step_s * 1e6:g} us step is too large for this driveline: its fastest "
                f"damped mode has |lambda|*h = {lam_h:.3g}, RK4 needs < {RK4_LIMIT} (use a smaller step, "
                f"or --integrator fast)")
    if wh >= RK4_LIMIT:
        return (f"likely cause: the {step_s * 1e6:g} us step is too large for that stiffness/inertia: "
                f"{fastest}, RK4 needs omega*h < {RK4_LIMIT} (lower the stiffness, raise the inertia, "
                f"or use a smaller step)")
    return (f"likely cause: a stiffness, inertia or damping far outside its physical range ({fastest}, "
            f"within RK4's limit {RK4_LIMIT} for the linear model; stops, lash and clutch are not in it)")


@dataclass(frozen=True)
class InitialCondition:
    """Where a run starts: engine speed, vehicle speed, gear; every spring relaxed,
    every lash zone centred in its dead band."""

    engine_speed_rpm: float = 800.0
    vehicle_speed_m_s: float = 0.0  # negative = rolling backwards
    gear: str = "first"
    clutch_pedal: float = 1.0  # 1 = fully down (clutch open)
    throttle: float = 0.0

    def __post_init__(self) -> None:
        if self.gear not in GEARS:
            raise ValueError(f"initial.gear must be one of {GEARS}, got {self.gear!r}")
        for name in ("engine_speed_rpm", "vehicle_speed_m_s", "clutch_pedal", "throttle"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"initial.{name} must be finite")
        if self.engine_speed_rpm < 0:
            raise ValueError("initial.engine_speed_rpm must be >= 0")
        for name in ("clutch_pedal", "throttle"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"initial.{name} must be within 0..1")


MAX_START_SPEED_M_S = 100.0  # 360 km/h: a start beyond it is a typing error, not a manoeuvre


def _check_start(m: VehicleModel, ic: InitialCondition) -> None:
    """A start no car can be in is refused (main ran an FMU started at 1e9 r/min and reported its
    3049 N m peak; 1e6 m/s gave 4e8 N m)."""
    if ic.engine_speed_rpm > m.engine.rev_limit_rpm:
        raise ParameterError(f"initial.engine_speed_rpm {ic.engine_speed_rpm:g} r/min is above the engine's rev "
                             f"limit (engine.rev_limit_rpm {m.engine.rev_limit_rpm:g} r/min)")
    if abs(ic.vehicle_speed_m_s) > MAX_START_SPEED_M_S:
        raise ParameterError(f"initial.vehicle_speed_m_s {ic.vehicle_speed_m_s:g} m/s is beyond "
                             f"+-{MAX_START_SPEED_M_S:g} m/s ({MAX_START_SPEED_M_S * 3.6:g} km/h)")


@dataclass(frozen=True)
class Outputs:
    """Live output record at one instant (SI units; torques are spring + damper)."""

    time_s: float
    angle_rad: tuple[float, ...]  # per inertia, layout.INERTIAS order
    speed_rad_s: tuple[float, ...]
    net_torque_nm: tuple[float, ...]  # J * alpha per inertia
    element_torque_nm: tuple[float, ...]  # layout.ELEMENTS order
    driveshaft_torque_lh_nm: float
    driveshaft_torque_rh_nm: float
    tyre_force_lh_n: float  # longitudinal: contact force (no slip: tyre torque / radius)
    tyre_force_rh_n: float
    wheel_speed_lh_rad_s: float
    wheel_speed_rh_rad_s: float
    engine_speed_rpm: float
    engine_torque_nm: float
    throttle_effective: float  # after idle / speed governors
    clutch_torque_nm: float
    clutch_slip_rad_s: float
    clutch_stuck: bool
    clamp_load_n: float
    diverged: bool
    # tyre-road contact (no slip: vehicle speed = wheel speed x radius, slip 0, load = m g / 2)
    vehicle_speed_lh_m_s: float = 0.0
    vehicle_speed_rh_m_s: float = 0.0
    slip_ratio_lh: float = 0.0
    slip_ratio_rh: float = 0.0
    wheel_load_lh_n: float = 0.0
    wheel_load_rh_n: float = 0.0

    @property
    def clutch_state(self) -> str:
        """"locked" (stuck), "open" (no clamp load) or "slipping": one of CLUTCH_STATES."""
        return "locked" if self.clutch_stuck else ("open" if self.clamp_load_n <= 0 else "slipping")


CLUTCH_STATES = ("open", "slipping", "locked")  # index = the FMU's / live view's integer clutch state


class Simulator:
    """A driveline simulation that advances in chunks of steps in compiled code.

    ``governor_speed_rpm``: the engine management's speed set-point (a launch limiter;
    None: the rev limit). ``clamp_ramp_s``: the clutch's clamp load rises from 0 to its
    maximum in this time once the pedal is released (a scenario's ramp; None: as fast as
    the release system's rate limit allows).
    ``integrator="rk4"`` (the reference): fixed 10 us RK4 steps, as the study.
    ``integrator="fast"``: :mod:`sim_core.implicit`, macro steps of ``step_s`` (default
    0.5 ms, the output grid) with error-controlled implicit sub-steps inside; for batch
    runs and sweeps (docs/performance.md).
    ``record_channels="series"``: record only ``layout.series_channels`` (time, speeds,
    coupling torques, energies, clutch temperatures: what a sweep's outputs are read off),
    the same values in a buffer of a third of the width; ``history()`` names its columns.
    ``record_torques`` (with ``"series"``): of the couplings' torques, only these couplings'
    (names; None: every one): the fast integrator then evaluates just those laws at a record,
    not the whole right-hand side; the other torque channels are not in the history.
    """

    def __init__(
        self,
        params: VehicleModel | None = None,
        initial: InitialCondition = InitialCondition(),
        *,
        governor_speed_rpm: float | None = None,
        clamp_ramp_s: float | None = None,
        step_s: float | None = None,
        record_interval_s: float | None = None,
        integrator: str = "rk4",
        record_channels: str = "all",
        record_torques: Sequence[str] | None = None,
    ) -> None:
        self.params = params if params is not None else load_params()
        self.initial = initial
        _check_start(self.params, initial)
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
        self.integrator = integrator
        self.step_s = check_step_s(step_s, integrator)
        self.governor_speed_rpm = governor_speed_rpm
        self.plant = build_plant(self.params, initial.gear, governor_speed_rpm, clamp_ramp_s)
        self.description = self.plant.description
        if integrator == "fast" and (refusal := fast_refusal_of(self.params, self.description)):
            raise FastRefused(f"{self.params.source}: {refusal[0]}: use --integrator rk4", why=refusal[1])
        self.layout = lay = self.plant.layout
        self._p = self.plant.p
        self._k = codegen.scalar_kernels(self.description)  # the compiled kernels of this topology
        ch = lay.channel
        self._hub = (ch("time_s"), ch("tyre_force_lh_n"), ch("tyre_force_rh_n"),
                     ch("torque_driveshaft_lh_nm"), ch("torque_driveshaft_rh_nm"))
        first = lay.inertia_names[0]
        self._oi = {name: ch(name) for name in (  # where output() finds its fields in the record row
            "time_s", "torque_driveshaft_lh_nm", "torque_driveshaft_rh_nm", "tyre_force_lh_n", "tyre_force_rh_n",
            "engine_torque_nm", "throttle_effective", "clutch_torque_nm", "clutch_slip_rad_s", "clutch_stuck",
            "clamp_load_n", "vehicle_speed_lh_m_s", "vehicle_speed_rh_m_s", "slip_ratio_lh", "slip_ratio_rh",
            "wheel_load_lh_n", "wheel_load_rh_n")}
        self._oi.update(angle=ch(f"angle_{first}_rad"), speed=ch(f"speed_{first}_rad_s"),
                        net=ch(f"net_torque_{first}_nm"), torque=ch(f"torque_{lay.coupling_names[0]}_nm"),
                        belt_l=self.description.road.a, belt_r=self.description.road.b,
                        engine=self.description.engine.b)
        if record_channels not in ("all", "series"):
            raise ValueError(f"record_channels must be 'all' or 'series', got {record_channels!r}")
        self._rec_columns = lay.series_channels if record_channels == "series" else None
        self._rec_width = lay.n_ch if self._rec_columns is None else len(self._rec_columns)
        # record_torques: the series row in an order with the kept channels first (perm: series
        # channel j -> buffer column); the fast kernel writes it so, RK4's rows are picked after
        self._perm = self._want = np.zeros(0, dtype=np.int64)
        self._keep: np.ndarray | None = None
        if record_torques is not None:
            self._pick_torques(record_channels, record_torques)
        if record_interval_s is None:
            self._rec_every = 0
        else:
            self._rec_every = max(1, int(round(record_interval_s / self.step_s)))
        self.reset()

    # -- state -----------------------------------------------------------------------
    def reset(self) -> None:
        m, ic, desc, lay = self.params, self.initial, self.description, self.layout
        x = np.zeros(lay.n_x)
        n = desc.n_dof
        x[n:2 * n] = desc.rigid_speeds(ic.vehicle_speed_m_s / m.vehicle.tyre_radius_m, ic.engine_speed_rpm * RPM)
        if lay.road_law == "tyre_road":
            x[lay.state("vehicle_speed_lh")] = x[lay.state("vehicle_speed_rh")] = ic.vehicle_speed_m_s  # treads relaxed
        target = self.governor_speed_rpm
        # preset the governor integral so a held engine speed starts in equilibrium
        x[lay.state("governor")] = steady_throttle(m, target if target is not None else ic.engine_speed_rpm)
        self._x = x
        self._z = np.zeros(N_Z)
        self._z[Z_LOCK_T] = -1.0
        rel = m.clutch.release
        self._z[Z_CLAMP] = m.clutch.max_clamp_load_n * float(
            np.interp(ic.clutch_pedal, np.array(rel.pedal_points, dtype=float),
                      np.array(rel.clamp_fraction_points, dtype=float)))
        self._u = np.array([ic.clutch_pedal, ic.throttle], dtype=float)
        self._step = 0
        self._target_s = 0.0
        self._peaks = np.zeros((len(lay.peak_rows), 4))
        self._peaks[:, 0] = -np.inf
        self._peaks[:, 2] = np.inf
        self._chunks: list[np.ndarray] = []
        self._series: np.ndarray | None = None  # record_channels="series": one buffer, rows [:_used]
        self._used = 0
        self._out = np.zeros((1, lay.n_ch))
        self._hist = I.new_hist(n)  # the fast integrator's error control, carried between calls
        self._work = np.zeros(I.N_STATS)
        self._run(0)  # fills the output row for t = 0

    @property
    def time_s(self) -> float:
        return self._step * self.step_s

    @property
    def steps(self) -> int:
        return self._step

    @property
    def state(self) -> np.ndarray:
        """A copy of the continuous state vector (see kernel.py for its layout)."""
        return self._x.copy()

    @property
    def diverged(self) -> bool:
        return bool(self._z[Z_DIVERGED])

    @property
    def inputs(self) -> tuple[float, float]:
        return float(self._u[U_PEDAL]), float(self._u[U_THROTTLE])

    @property
    def inertia_names(self) -> tuple[str, ...]:
        """The inertias of this simulator's driveline, the order of Outputs' per-inertia tuples
        (the reference driveline's, sim_core.INERTIAS, plus any a parameter section attaches)."""
        return self.layout.inertia_names

    # -- inputs ----------------------------------------------------------------------
    def set_inputs(self, clutch_pedal: float | None = None, throttle: float | None = None) -> None:
        """Set inputs held from now on; values must be finite and within 0..1."""
        for name, v in (("clutch_pedal", clutch_pedal), ("throttle", throttle)):
            if v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ValueError(f"{name} must be a number, got {type(v).__name__}")
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"{name} must be a finite number within 0..1, got {v!r}")
        if clutch_pedal is not None:
            self._u[U_PEDAL] = float(clutch_pedal)
        if throttle is not None:
            self._u[U_THROTTLE] = float(throttle)

    # -- stepping ----------------------------------------------------------------------
    def advance(self, dt_s: float) -> Outputs:
        """Advance by an interval; leftover fractions of a step carry to the next call."""
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"dt_s must be finite and >= 0, got {dt_s!r}")
        self._target_s += dt_s
        return self.advance_to(self._target_s)

    def advance_to(self, t_s: float, output: bool = True) -> Outputs | None:
        """Advance to simulated time ``t_s`` (to the step at or just before it); returns
        ``output()`` (``output=False``: nothing, for a caller that reads ``hub_values``)."""
        self._target_s = max(self._target_s, t_s)
        n = int(math.floor(t_s / self.step_s + 1e-9)) - self._step
        self._run(max(n, 0))
        return self.output() if output else None

    def advance_steps(self, n: int) -> Outputs:
        self._run(int(n))
        self._target_s = max(self._target_s, self.time_s)
        return self.output()

    def _run(self, n: int) -> None:
        """Advance n steps, in calls of the compiled kernel of bounded work: the interpreter
        gets control back between them, so Ctrl-C and signal handlers act within a fraction
        of a second however long the run (compiled code cannot see a signal)."""
        if self.diverged:
            raise SimulationDiverged(f"state became non-finite at t = {self.time_s:.6f} s; reset() first")
        left = n
        while True:
            m = left if self.integrator == "fast" else min(left, RK4_CHUNK_STEPS)
            rec_rows = (m // self._rec_every + 2) if self._rec_every else 1
            rec = self._series_room(rec_rows) if self._rec_columns is not None else np.empty((rec_rows, self._rec_width))
            self._z[Z_NREC] = 0
            if self.integrator == "fast":
                # every argument given: with defaults left out numba's dispatcher takes its slow
                # path (typing each argument in Python), 0.18 ms a call against 1.6 us
                done = self._k.advance_fast(self._x, self._z, self._u, m, self._step, self.step_s, self._p, rec,
                                            self._rec_every, self._peaks, self._out, self._work, self._hist,
                                            FAST_CHUNK_SUBSTEPS, I.DEFAULT_ATOL_NM, I.DEFAULT_RTOL, I.DEFAULT_THETA,
                                            self._perm, self._want)
            else:
                done = self._k.advance(self._x, self._z, self._u, m, self._step, self.step_s, self._p, rec,
                                       self._rec_every, self._peaks, self._out)
            rows = int(self._z[Z_NREC])
            if self._rec_columns is not None:
                self._used += rows if self._rec_every else 0
            elif self._rec_every and rows > 0:
                # keep the buffer itself when it is (nearly) full; copy only small tails
                self._chunks.append(rec[:rows] if rows >= rec.shape[0] - 2 else rec[:rows].copy())
            self._step += done
            left -= done
            if self.diverged or left <= 0:
                break
        if self.diverged:
            if self.integrator == "fast" and self._work[I.ST_FAILED] == I.FAIL_BUDGET:
                raise SimulationDiverged(
                    f"the fast integrator gave up at t = {self.time_s:.6f} s: its error control shrank the sub-steps "
                    f"far below {I.H_MIN_S * 1e6:g} us within one {self.step_s * 1e3:g} ms step (an element far "
                    f"stiffer or lighter than the driveline around it, e.g. a stiffness of 1e11 N m/rad or more); "
                    f"check the parameter values, or use --integrator rk4 with a smaller --step")
            if self.integrator == "fast":
                raise SimulationDiverged(
                    f"the fast integrator could not solve a step at t = {self.time_s:.6f} s even in "
                    f"{I.H_MIN_S * 1e6:g} us sub-steps: sustained clutch stick-slip (judder, repeated "
                    f"re-slips) and extreme element values are outside what it handles; use --integrator rk4")
            raise rk4_diverged(self.time_s, self.params, self.initial.gear, self.step_s)

    def _pick_torques(self, record_channels: str, names: Sequence[str]) -> None:
        lay = self.layout
        if record_channels != "series":
            raise ValueError("record_torques needs record_channels='series'")
        if isinstance(names, str) or not all(isinstance(n, str) for n in names):
            raise ValueError(f"record_torques must be a list of coupling names, got {names!r}")
        unknown = [n for n in names if n not in lay.coupling_names]
        if unknown:
            raise ValueError(f"record_torques: no coupling {unknown[0]!r} (couplings: {', '.join(lay.coupling_names)})")
        dropped = {f"torque_{c}_nm" for c in lay.coupling_names if c not in names}
        series = lay.series_channels
        kept = tuple(c for c in series if c not in dropped)
        order = kept + tuple(c for c in series if c in dropped)
        self._rec_columns = kept
        if self.integrator == "fast":
            self._perm = np.array([order.index(c) for c in series], dtype=np.int64)
            self._want = np.array([c in names for c in lay.coupling_names], dtype=np.int64)
        else:  # RK4 evaluates every torque at every step anyway: its series rows, picked in history()
            self._keep = np.array([series.index(c) for c in kept], dtype=np.int64)

    def _series_room(self, rows: int) -> np.ndarray:
        """Room for ``rows`` more series rows: the rest of the one buffer, grown when too small
        (to twice its size at least, so a run of many calls copies each row O(1) times); a
        history is then that buffer's rows [:_used], joined from nothing (a sweep's run is two
        calls: to the pedal release, to the end)."""
        buf, used = self._series, self._used
        if not self._rec_every:
            return np.empty((1, self._rec_width))
        if buf is None or used + rows > buf.shape[0]:
            size = used + rows if buf is None else max(used + rows, 2 * buf.shape[0])
            grown = np.empty((size, self._rec_width))
            if used:
                grown[:used] = buf[:used]
            self._series = buf = grown
        return buf[used:]  # C-contiguous: whole rows

    # -- outputs -------------------------------------------------------------------------
    def hub_values(self) -> tuple[float, float, float, float, float]:
        """(time_s, tyre_force_lh_n, tyre_force_rh_n, driveshaft_torque_lh_nm,
        driveshaft_torque_rh_nm) of the latest record, the same values as ``output()``
        without building the whole record (the live node's per-tick path)."""
        r = self._out[0]
        t, fl, fr, sl, sr = self._hub
        return float(r[t]), float(r[fl]), float(r[fr]), float(r[sl]), float(r[sr])

    def copy_record(self, buf: np.ndarray | None = None) -> np.ndarray:
        """A copy of the latest output record (into ``buf`` if given), for ``output(record)``."""
        if buf is None:
            return self._out[0].copy()
        buf[:] = self._out[0]
        return buf

    def output(self, record: np.ndarray | None = None) -> Outputs:
        """The latest output record (or one saved by ``copy_record``)."""
        r = self._out[0] if record is None else record
        o = self._oi
        n, ne = self.layout.n_dof, self.layout.n_couplings
        w = r[o["speed"]:o["speed"] + n]
        return Outputs(
            time_s=float(r[o["time_s"]]),
            angle_rad=tuple(r[o["angle"]:o["angle"] + n].tolist()),
            speed_rad_s=tuple(w.tolist()),
            net_torque_nm=tuple(r[o["net"]:o["net"] + n].tolist()),
            element_torque_nm=tuple(r[o["torque"]:o["torque"] + ne].tolist()),
            driveshaft_torque_lh_nm=float(r[o["torque_driveshaft_lh_nm"]]),
            driveshaft_torque_rh_nm=float(r[o["torque_driveshaft_rh_nm"]]),
            tyre_force_lh_n=float(r[o["tyre_force_lh_n"]]),
            tyre_force_rh_n=float(r[o["tyre_force_rh_n"]]),
            wheel_speed_lh_rad_s=float(w[o["belt_l"]]),
            wheel_speed_rh_rad_s=float(w[o["belt_r"]]),
            engine_speed_rpm=float(w[o["engine"]] / RPM),
            engine_torque_nm=float(r[o["engine_torque_nm"]]),
            throttle_effective=float(r[o["throttle_effective"]]),
            clutch_torque_nm=float(r[o["clutch_torque_nm"]]),
            clutch_slip_rad_s=float(r[o["clutch_slip_rad_s"]]),
            clutch_stuck=bool(r[o["clutch_stuck"]] > 0.5),
            clamp_load_n=float(r[o["clamp_load_n"]]),
            diverged=self.diverged if record is None else False,  # a saved record predates a divergence
            vehicle_speed_lh_m_s=float(r[o["vehicle_speed_lh_m_s"]]),
            vehicle_speed_rh_m_s=float(r[o["vehicle_speed_rh_m_s"]]),
            slip_ratio_lh=float(r[o["slip_ratio_lh"]]),
            slip_ratio_rh=float(r[o["slip_ratio_rh"]]),
            wheel_load_lh_n=float(r[o["wheel_load_lh_n"]]),
            wheel_load_rh_n=float(r[o["wheel_load_rh_n"]]),
        )

    def peak(self, element: str) -> Peak:
        """Largest-magnitude torque of an element (or ``"clutch"``) over every step since the
        last reset, as ``History.peak`` (no recording needed)."""
        return peak_of(self._peaks, self.layout.peak_rows, element)

    def history(self) -> History:
        """Everything recorded so far (needs ``record_interval_s``)."""
        if not self._rec_every:
            raise RuntimeError("this Simulator was built without record_interval_s")
        if self._rec_columns is not None:
            data = self._series[:self._used] if self._series is not None else np.empty((0, self._rec_width))
            if self._keep is not None:
                data = data[:, self._keep]
            elif self._perm.shape[0]:
                data = data[:, :len(self._rec_columns)]  # a view: the kernel wrote the kept columns first
        else:
            if len(self._chunks) > 1:
                self._chunks = [np.concatenate(self._chunks)]  # later calls need not join again
            data = self._chunks[0] if self._chunks else np.empty((0, self._rec_width))
        return History(
            data=data,
            columns=self._rec_columns,
            peaks=self._peaks.copy(),
            lockup_time_s=float(self._z[Z_LOCK_T]) if self._z[Z_STUCK] > 0.5 else None,
            breakaways=int(self._z[Z_BREAKAWAY]),
            step_s=self.step_s,
            params=self.params,
            gear=self.initial.gear,
            integrator=self.integrator,
            description=self.description,
        )

    @property
    def work(self) -> dict:
        """What the integrator did so far: steps (rk4), or macro steps, sub-steps, Newton
        passes and rejected sub-steps (fast)."""
        if self.integrator != "fast":
            return {"integrator": "rk4", "steps": self._step}
        return {"integrator": "fast", "macro_steps": self._step, "substeps": int(self._work[I.ST_SUBSTEPS]),
                "newton_passes": int(self._work[I.ST_NEWTON]), "rejected_substeps": int(self._work[I.ST_REJECTED])}
