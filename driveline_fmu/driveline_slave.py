"""The FMI 2.0 co-simulation slave of the driveline (pythonfmu): this file is the FMU's script.

``driveline fmu export`` packs it with a copy of ``sim_core`` and the parameter file into
``resources/`` of the FMU. Each communication step sets the two inputs and advances the
same ``sim_core.Simulator`` that ``driveline simulate``, the ROS node and bag replay drive
(10 us RK4 steps, or the fast integrator, in compiled code inside the step).

Variables (FMI names; units in the names as everywhere in the project):
- inputs: ``clutch_pedal`` (0..1, 1 = pedal fully down, clutch open), ``throttle`` (0..1);
  held over the step (zero-order hold). A NaN or out-of-range value is refused with a
  warning in the FMU log and the last good value is kept (the node's rule).
- outputs: hub (half-shaft) torques, tyre forces, wheel and engine speeds, engine torque,
  clutch slip, torque, clamp load and state (0 open, 1 slipping, 2 locked), and the peak
  hub torques since the start over every internal step (so a 10 ms master still sees the
  10 us peak).
- parameters (fixed): the run set-up (initial engine speed, launch limiter, clamp ramp,
  integrator ...) and every scalar of the vehicle parameter set under its dotted name
  (``clutch.mu_kinetic``), start values from the exported file; validated by
  ``sim_core.load_params`` when initialisation ends.

Failures (a bad parameter, a divergence, a bad communication step) end the instance with
fmi2Fatal, the reason in the FMU log and as one line on stderr (pythonfmu passes a Python
FMU's log on only with logging on). pythonfmu gives a Python slave no fmi2Error, and its
fmi2Discard reads as "terminated" (fmpy then returns the partial result as if complete),
so a failed run is never reported as a discard.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from xml.etree.ElementTree import SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status
from pythonfmu.default_experiment import DefaultExperiment

_HERE = Path(__file__).resolve().parent
if (_HERE / "sim_core").is_dir() and str(_HERE) not in sys.path:  # inside an FMU: the bundled sim_core
    sys.path.insert(0, str(_HERE))

RUNTIME = "Python >= 3.11 with numpy, scipy, numba and pyyaml in the host process (docs/fmu.md)"


def _say(message: str) -> None:
    """One line on stderr: what a user sees when the master does not show the FMU log."""
    print(f"driveline FMU: {message}", file=sys.stderr, flush=True)


try:
    from sim_core.params import VehicleModel, load_params  # noqa: E402
    from sim_core.simulator import CLUTCH_STATES, INTEGRATORS, InitialCondition, Simulator  # noqa: E402
except ImportError as exc:  # the master only says "failed to instantiate"
    _say(f"cannot load the model ({exc}): it needs {RUNTIME}")
    raise

# pythonfmu 0.7 releases the slave object, its log queue and its class once more than it
# holds them after a Python exception (PySlaveInstance::handle_py_exception and the
# destructor both drop them): a use-after-free that crashed fmpy's process at exit or at
# the next garbage collection. Each instance that fails keeps one more reference here.
_FAILED: list = []


class FmuFailure(RuntimeError):
    """The instance cannot go on: reported to the master as fmi2Fatal."""

PARAMS_FILE = "driveline_params.yaml"  # in resources/, written by driveline_fmu.export

# (name, start, description): the run set-up; defaults = the start of the nominal snap-start
RUN_PARAMETERS = (
    ("initial_engine_speed_rpm", 2400.0, "engine speed at the start (at rest, spring relaxed)"),
    ("initial_vehicle_speed_m_s", 0.0, "vehicle speed at the start; negative = rolling backwards"),
    ("initial_clutch_pedal", 1.0, "pedal position the release system starts from (its clamp load; 1 = open)"),
    ("launch_speed_rpm", 2400.0, "engine-management launch limiter set-point; 0 = off (rev limit only)"),
    ("clamp_ramp_s", 0.1, "clamp load rises 0 -> max in this time at pedal release (the snap-start's ramp); "
                          "0 = the release system's own rate limit (clutch.release.rate_limit_n_per_s)"),
    ("step_s", 0.0, "integrator step, s; 0 = its default (RK4 1e-5, fast 5e-4)"),
)
RUN_STRINGS = (
    ("integrator", "rk4", "rk4 = fixed 10 us RK4, the reference; fast = the implicit integrator"),
    ("gear", "first", "gear engaged: first or reverse"),
)
# (attribute, FMI name, description): outputs read off sim_core's Outputs record
OUTPUTS = (
    ("driveshaft_torque_lh_nm", "wheel_torque_lh_nm", "LH hub (half-shaft) torque, spring + damper"),
    ("driveshaft_torque_rh_nm", "wheel_torque_rh_nm", "RH hub (half-shaft) torque, spring + damper"),
    ("tyre_force_lh_n", "tyre_force_lh_n", "LH tyre longitudinal force"),
    ("tyre_force_rh_n", "tyre_force_rh_n", "RH tyre longitudinal force"),
    ("wheel_speed_lh_rad_s", "wheel_speed_lh_rad_s", "LH wheel (tyre belt) speed"),
    ("wheel_speed_rh_rad_s", "wheel_speed_rh_rad_s", "RH wheel (tyre belt) speed"),
    ("engine_speed_rpm", "engine_speed_rpm", "engine speed"),
    ("engine_torque_nm", "engine_torque_nm", "engine torque"),
    ("clutch_slip_rad_s", "clutch_slip_rad_s", "clutch slip speed, flywheel minus plate"),
    ("clutch_torque_nm", "clutch_torque_nm", "torque carried by the clutch"),
    ("clamp_load_n", "clamp_load_n", "clutch clamp load"),
)


def vehicle_scalars(params: VehicleModel, prefix: str = "") -> list[tuple[str, object, str]]:
    """(dotted key, value, description) of every scalar of a parameter set: numbers and
    texts; lists (curves, stage tables) and unset optional values stay as in the file."""
    out = []
    for f in dataclasses.fields(params):
        if f.metadata.get("internal") or f.name == "name":
            continue
        v = getattr(params, f.name)
        if dataclasses.is_dataclass(v):
            out += vehicle_scalars(v, prefix + f.name + ".")
        elif isinstance(v, (bool, int, float, str)):
            out.append((prefix + f.name, v, f.metadata.get("doc", "")))
    return out


class Driveline(Fmi2Slave):
    """FWD driveline (ros-driveline's sim_core): clutch pedal and throttle in, wheel torques out."""

    author = "ros-driveline"
    description = ("Lumped-parameter torsional FWD driveline (backlash, multi-stage clutch damper, stick-slip "
                   "clutch), 10 us RK4 inside each communication step; needs Python 3 with numpy, scipy, "
                   "numba and pyyaml in the host process (see the project's docs/fmu.md)")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=5.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        resources = Path(self.resources) if self.resources else _HERE
        self._file = resources / PARAMS_FILE
        self._base = load_params(self._file if self._file.exists() else None)
        self._values: dict[str, object] = {}
        self.sim: Simulator | None = None
        self._u = [1.0, 1.0]  # clutch_pedal, throttle
        self._good = [1.0, 1.0]
        self._out: dict[str, float] = {name: 0.0 for _, name, _ in OUTPUTS}
        self._out.update(peak_wheel_torque_lh_nm=0.0, peak_wheel_torque_rh_nm=0.0)
        self._state = 0
        self._t0 = 0.0
        self._t_next: float | None = None  # where the next doStep must start
        self._refusing = [False, False]  # an input is being refused (warn once per bad stretch)
        self._off_grid_warned = False

        for i, (name, start, doc) in enumerate((("clutch_pedal", 1.0, "0..1, 1 = pedal fully down (clutch open)"),
                                               ("throttle", 1.0, "0..1"))):
            self._u[i] = start
            self.register_variable(Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                        start=start, description=doc,
                                        getter=lambda i=i: self._u[i], setter=lambda v, i=i: self._set_u(i, v)))
        for _, name, doc in OUTPUTS:
            self._output(name, doc)
        self._output("peak_wheel_torque_lh_nm", "LH hub torque of largest magnitude since the start, over every step")
        self._output("peak_wheel_torque_rh_nm", "RH hub torque of largest magnitude since the start, over every step")
        self.register_variable(Integer("clutch_state", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete,
                                       description="0 = open (no clamp load), 1 = slipping, 2 = locked",
                                       getter=lambda: self._state))
        self.register_variable(Boolean("clutch_locked", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete, description="clutch stuck (no slip)",
                                       getter=lambda: self._state == 2))

        for name, start, doc in RUN_PARAMETERS:
            self._parameter(Real, name, start, doc)
        for name, start, doc in RUN_STRINGS:
            self._parameter(String, name, start, doc)
        for key, value, doc in vehicle_scalars(self._base):
            kind = String if isinstance(value, str) else Integer if isinstance(value, int) else Real
            self._parameter(kind, key, value, doc)

    def to_xml(self, model_options=None):
        """pythonfmu's description plus ModelStructure/InitialUnknowns: every output is
        calculated at initialisation, which FMI 2.0 wants listed (fmpy's validation checks it)."""
        root = super().to_xml(model_options or {})
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        if outputs is not None and structure.find("InitialUnknowns") is None:
            initial = SubElement(structure, "InitialUnknowns")
            for unknown in outputs:
                SubElement(initial, "Unknown", attrib=dict(unknown.attrib))
        return root

    # -- variables ---------------------------------------------------------------------
    def _output(self, name: str, doc: str) -> None:
        self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    description=doc, getter=lambda: self._out[name],
                                    setter=lambda v: self._fail(f"{name} is an output: a master cannot set it")))

    def _parameter(self, kind, name: str, start, doc: str) -> None:
        self._values[name] = start
        self.register_variable(kind(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                    start=start, description=doc or None,
                                    getter=lambda: self._values[name],
                                    setter=lambda v: self._set_parameter(name, v)), nested=False)

    def _set_parameter(self, name: str, v) -> None:
        if self.sim is not None:  # the run is built: the value would not be used, so keep reporting the used one
            self._warn(f"parameter {name} is fixed: set to {v!r} after initialisation, ignored "
                       f"(still {self._values[name]!r}); set it before fmi2ExitInitializationMode or after fmi2Reset")
            return
        self._values[name] = v

    def _set_u(self, i: int, v: float) -> None:
        self._u[i] = v  # checked when the step uses it

    # -- reporting -------------------------------------------------------------------------
    def _warn(self, message: str) -> None:
        self.log(f"driveline: {message}", Fmi2Status.warning)
        _say(f"warning: {message}")

    def _fail(self, message: str):
        """Log, say on stderr and end the instance (fmi2Fatal); never returns."""
        self.log(f"driveline: {message}", Fmi2Status.fatal)
        _say(message)
        _FAILED.extend((self, self.log_queue, type(self)))
        raise FmuFailure(message)

    def _guarded(self, call, *args):
        """pythonfmu's variable access: a wrong value reference or type ends the instance cleanly."""
        try:
            return call(*args)
        except FmuFailure:
            raise
        except Exception as exc:  # noqa: BLE001 - every escape must go through _fail (see _FAILED)
            self._fail(f"{call.__name__}: {exc}")

    def get_real(self, vrs):
        return self._guarded(super().get_real, vrs)

    def get_integer(self, vrs):
        return self._guarded(super().get_integer, vrs)

    def get_boolean(self, vrs):
        return self._guarded(super().get_boolean, vrs)

    def get_string(self, vrs):
        return self._guarded(super().get_string, vrs)

    def set_real(self, vrs, values):
        self._guarded(super().set_real, vrs, values)

    def set_integer(self, vrs, values):
        self._guarded(super().set_integer, vrs, values)

    def set_boolean(self, vrs, values):
        self._guarded(super().set_boolean, vrs, values)

    def set_string(self, vrs, values):
        self._guarded(super().set_string, vrs, values)

    # -- FMI calls -----------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._t0 = float(start_time or 0.0)  # the simulator's time 0

    def exit_initialization_mode(self):
        try:
            self.sim = self._build()
        except ValueError as exc:  # ParameterError too: the key and why, worded for the FMU's parameters
            text = str(exc)
            if text.startswith("--set "):
                text = "parameter " + text[len("--set "):]
            self._fail(text.replace("initial.gear", "parameter gear").replace("initial.", "parameter initial_"))
        except Exception as exc:  # noqa: BLE001
            self._fail(f"initialisation failed: {type(exc).__name__}: {exc}")
        self._read()

    def _build(self) -> Simulator:
        v = self._values
        overrides = {key: v[key] for key, value, _ in vehicle_scalars(self._base) if v[key] != value}
        params = load_params(self._file if self._file.exists() else None, overrides)
        integrator = str(v["integrator"])
        if integrator not in INTEGRATORS:
            raise ValueError(f"parameter integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
        ramp, launch = float(v["clamp_ramp_s"]), float(v["launch_speed_rpm"])
        for name, x in (("clamp_ramp_s", ramp), ("launch_speed_rpm", launch), ("step_s", float(v["step_s"]))):
            if not (math.isfinite(x) and x >= 0):
                raise ValueError(f"parameter {name} must be finite and >= 0, got {x!r}")
        pedal = float(v["initial_clutch_pedal"])
        for i, name in enumerate(("clutch_pedal", "throttle")):
            self._check_input(i, name)
        initial = InitialCondition(engine_speed_rpm=float(v["initial_engine_speed_rpm"]),
                                   vehicle_speed_m_s=float(v["initial_vehicle_speed_m_s"]),
                                   gear=str(v["gear"]), clutch_pedal=pedal, throttle=self._good[1])
        return Simulator(params, initial, governor_speed_rpm=launch if launch > 0 else None,
                         clamp_ramp_s=ramp if ramp > 0 else None,
                         step_s=float(v["step_s"]) or None, integrator=integrator)

    def _check_input(self, i: int, name: str) -> None:
        v = self._u[i]
        if isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 1.0:
            self._good[i] = float(v)
            self._refusing[i] = False
            return
        if not self._refusing[i]:  # once per stretch of bad values, not at every step
            self._warn(f"input {name} = {v!r} refused (must be finite, 0..1); keeping {self._good[i]:g} "
                       f"until a valid value comes")
            self._refusing[i] = True
        self._u[i] = self._good[i]

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.sim is None:
            self._fail("fmi2DoStep before initialisation (fmi2ExitInitializationMode) or after a failed one")
        if not (math.isfinite(step_size) and step_size >= 0.0 and math.isfinite(current_time)):
            self._fail(f"communication step size {step_size!r} s at t = {current_time!r} s: "
                       f"must be finite and >= 0")
        expected = self._t0 if self._t_next is None else self._t_next
        if abs(current_time - expected) > 0.5 * self.sim.step_s:
            self._fail(f"fmi2DoStep from t = {current_time!r} s, but the FMU is at t = {expected!r} s: it cannot "
                       f"go back or skip time (no FMU state get/set); fmi2Reset and run again")
        self._t_next = current_time + step_size
        self._check_input(0, "clutch_pedal")
        self._check_input(1, "throttle")
        self.sim.set_inputs(clutch_pedal=self._good[0], throttle=self._good[1])
        t_end = self._t_next - self._t0
        steps = t_end / self.sim.step_s
        if not self._off_grid_warned and abs(steps - round(steps)) > 1e-6:
            self._off_grid_warned = True
            self._warn(f"communication point t = {self._t_next!r} s is not a multiple of the {self.sim.integrator} "
                       f"step ({self.sim.step_s:g} s): inputs take effect and outputs are read at the last "
                       f"integrator step at or before each communication point (said once)")
        try:
            self.sim.advance_to(t_end, output=False)
        except Exception as exc:  # noqa: BLE001 - a divergence (SimulationDiverged) or a bug: the run is over
            self._fail(str(exc) or type(exc).__name__)
        self._read()
        return True

    def _read(self) -> None:
        o = self.sim.output()
        for attr, name, _ in OUTPUTS:
            self._out[name] = getattr(o, attr)
        for side in ("lh", "rh"):
            peak = self.sim.peak(f"driveshaft_{side}").torque_nm  # +-inf before the first step
            self._out[f"peak_wheel_torque_{side}_nm"] = (peak if math.isfinite(peak)
                                                        else getattr(o, f"driveshaft_torque_{side}_nm"))
        self._state = CLUTCH_STATES.index(o.clutch_state)
