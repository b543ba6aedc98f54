"""Vehicle parameter set: small frozen records with units in their names.

A parameter file (YAML, safe-loaded, or TOML) maps one-to-one onto these records.
Loading is strict: an unknown key, a missing key, a wrong type, NaN, or a value
outside its physical range is a :class:`ParameterError` naming the dotted key and
the file, so nothing reaches the compiled kernel unchecked.
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import math
import tomllib
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

from .errors import ParameterError
from .userfiles import short

REFERENCE_VEHICLE = "reference_vehicle.yaml"


def _bad(source: str, key: str, why: str) -> ParameterError:
    return ParameterError(f"{source}: {key}: {why}", key=key, why=why)


# --- field helpers: the check travels with the field --------------------------------
def _positive(doc: str = "") -> Any:
    return field(metadata={"check": "positive", "doc": doc})


def _nonneg(doc: str = "") -> Any:
    return field(metadata={"check": "nonneg", "doc": doc})


def _unit(doc: str = "") -> Any:
    return field(metadata={"check": "unit", "doc": doc})


def _any(doc: str = "") -> Any:
    return field(metadata={"check": "finite", "doc": doc})


def _choice(*allowed: str, doc: str = "") -> Any:
    return field(metadata={"check": "choice", "allowed": allowed, "doc": doc})


SLIP_TORQUE_LAWS = ("engine_limited", "capacity")
# Bounds of the validation layer against absurd values that would still simulate "fine":
MAX_GRADE_DEG = 45.0  # a 100 % grade: beyond it no tyre (mu ~ 1) holds the car, 1000 deg is no road
MAX_WOHLER_EXPONENT = 30.0  # S-N slopes of metals are 3..15; far above, range^m overflows the damage sums
# friction coefficients: below 0.01 no clutch or tyre grips (oiled steel ~0.05, a wet clutch
# ~0.1, a dry facing 0.25..0.6, ice ~0.1, a racing tyre ~1.7): 1e-320 passed as "> 0". The
# upper end only keeps out the absurd: mu = 5 is the tests' never-sliding tyre, a limit case
FRICTION_WITHIN = (0.01, 100.0, "a friction coefficient: oiled steel ~0.05, a dry facing 0.25..0.6, a racing "
                                "tyre ~1.7")


def _friction(doc: str) -> Any:
    return field(metadata={"check": "positive", "doc": doc, "within": FRICTION_WITHIN})


@dataclass(frozen=True)
class EngineParams:
    """Engine + flywheel (J1) and its management (idle and launch governors)."""

    inertia_kg_m2: float = _positive("engine + flywheel, J1")
    full_load_speed_rpm: tuple[float, ...] = _nonneg("breakpoints of the full-load curve")
    full_load_torque_nm: tuple[float, ...] = _nonneg("full-load (wide-open throttle) torque")
    friction_torque_nm: float = _nonneg("Coulomb part of engine friction")
    friction_nm_per_rad_s: float = _nonneg("viscous part of engine friction")
    idle_speed_rpm: float = _positive("idle governor set-point")
    idle_gain_per_rad_s: float = _nonneg("idle governor proportional gain (throttle per rad/s)")
    governor_gain_per_rad_s: float = _nonneg("speed governor proportional gain")
    governor_integral_gain_per_rad: float = _nonneg("speed governor integral gain")
    rev_limit_rpm: float = _positive("governor set-point when no launch speed is set")


@dataclass(frozen=True)
class ReleaseParams:
    """Clutch release system: pedal position -> clamp load, with a rate limit."""

    pedal_points: tuple[float, ...] = _unit("pedal travel, 0 = up, 1 = fully down")
    clamp_fraction_points: tuple[float, ...] = _unit("fraction of max clamp load")
    rate_limit_n_per_s: float = field(metadata={
        "check": "positive", "doc": "fastest clamp-load change the release system allows (the live node and "
                                    "bags; a scenario run takes it from the scenario's clamp_ramp_s)",
        "scenario_sets": "clamp_ramp_s"})


@dataclass(frozen=True)
class ClutchParams:
    """Dry single-plate clutch: friction interface J1-J2 and the plate J2."""

    plate_inertia_kg_m2: float = _positive("friction plate with damper hub, J2")
    faces: int = _positive("number of friction faces")
    facing_outer_radius_m: float = _positive("")
    facing_inner_radius_m: float = _positive("")
    effective_radius_m: float | None = _positive("overrides the uniform-pressure radius when set")
    mu_static: float = _friction("static friction coefficient")
    mu_kinetic: float = _friction("kinetic friction coefficient at zero slip")
    mu_kinetic_gradient_s_per_m: float = _any("d(mu_k)/d(Vs), Vs = slip speed x radius")
    max_clamp_load_n: float = _positive("diaphragm spring clamp load, fully engaged")
    stick_window_rad_s: float = _positive("Karnopp zero-slip window")
    slip_torque_law: str = _choice(*SLIP_TORQUE_LAWS, doc=(
        "torque carried while slipping: engine_limited = the study's law (the engine torque at the "
        "driver's throttle, limited to the kinetic capacity); capacity = the full kinetic capacity"))
    release: ReleaseParams = None  # type: ignore[assignment]


@dataclass(frozen=True)
class DamperParams:
    """Multi-stage clutch damper springs J2-J3, piecewise linear, ending on a stop."""

    drive_stage_stiffness_nm_per_deg: tuple[float, ...] = _positive("per stage, drive side")
    drive_stage_end_deg: tuple[float, ...] = _positive("angle at which each drive stage ends")
    coast_stage_stiffness_nm_per_deg: tuple[float, ...] = _positive("per stage, coast side")
    coast_stage_end_deg: tuple[float, ...] = _positive("angle (magnitude) each coast stage ends")
    stop_stiffness_nm_per_rad: float = _positive("stiffness once on the stop pins")
    linearise_stage: int = _nonneg("index of the drive stage used for the linear model")


@dataclass(frozen=True)
class GearboxParams:
    """Gearbox from input shaft (J3) to output shaft (J6), first gear engaged."""

    input_shaft_inertia_kg_m2: float = _positive("J3")
    first_gear_ratio: float = _positive("i1")
    reverse_gear_ratio: float = _positive("magnitude; reverse flips the sign")
    mesh_stiffness_nm_per_rad: float = _positive("first-gear mesh, at the pinion")
    mesh_half_backlash_deg: float = _nonneg("at the pinion")
    driven_gear_inertia_kg_m2: float = _positive("J4")
    synchro_inertia_kg_m2: float = _positive("J5")
    synchro_stiffness_nm_per_rad: float = _positive("J4-J5 dog engagement")
    synchro_half_backlash_deg: float = _nonneg("")
    output_shaft_inertia_kg_m2: float = _positive("J6")
    output_shaft_stiffness_nm_per_rad: float = _positive("J5-J6")


@dataclass(frozen=True)
class FinalDriveParams:
    ratio: float = _positive("i_fd")
    mesh_stiffness_nm_per_rad: float = _positive("at the pinion")
    mesh_half_backlash_deg: float = _nonneg("at the pinion")
    differential_inertia_kg_m2: float = _positive("J7, case + ring gear")


@dataclass(frozen=True)
class SideParams:
    """One driven side, differential spline to tyre belt."""

    spline_stiffness_nm_per_rad: float = _positive("J7-J8")
    spline_half_backlash_deg: float = _nonneg("")
    inboard_joint_inertia_kg_m2: float = _positive("J8")
    halfshaft_stiffness_nm_per_rad: float = _positive("J8-J9")
    hub_inertia_kg_m2: float = _positive("J9: hub, disc, rim")
    tyre_stiffness_nm_per_rad: float = _positive("J9-J10 torsional (tangential)")
    tyre_belt_inertia_kg_m2: float = _positive("belt part of J10")


@dataclass(frozen=True)
class VehicleParams:
    mass_kg: float = _positive("")
    tyre_radius_m: float = _positive("loaded rolling radius")
    rolling_resistance_coeff: float = _nonneg("f")
    drag_coeff: float = _nonneg("Cw")
    frontal_area_m2: float = _nonneg("A")
    air_density_kg_m3: float = _nonneg("rho")
    headwind_m_s: float = _any("v0 in (v - v0)^2")
    grade_deg: float = field(metadata={
        "check": "finite", "doc": "road grade, positive uphill",
        "within": (-MAX_GRADE_DEG, MAX_GRADE_DEG, "a 100 % grade: beyond it no tyre holds the car")})
    standstill_speed_m_s: float = _positive("speed below which rolling resistance fades linearly")


@dataclass(frozen=True)
class DampingParams:
    """Modal damping ratios turned into element dampers (least squares)."""

    driveline_ratio: float = _nonneg("zeta for metallic driveline modes")
    tyre_ratio: float = _nonneg("zeta for tyre-dominated modes")
    tyre_energy_fraction: float = _unit("modal strain-energy share in tyres that makes a mode tyre-dominated")
    element_min_ratio: float = _unit(
        "lower bound of every element damper, as a fraction of the critical damping of the element "
        "against the reduced inertia of its two ends (0 = the least-squares fit alone)")


@dataclass(frozen=True)
class DurabilityParams:
    """Fatigue evaluation of torque histories (rainflow counts, Basquin S-N curve, Miner's
    rule). Post-processing only: the simulation never reads it."""

    wohler_exponent: float = field(metadata={
        "check": "positive", "doc": "Basquin slope m of the S-N curve: N = N_ref (T_ref / T)^m",
        "within": (0.0, MAX_WOHLER_EXPONENT, "S-N slopes of metals are 3..15")})
    reference_cycles: float = _positive("cycle count N_ref at which the damage-equivalent torque is stated")


# Sections that do not change the simulated dynamics (parameter-set identities that stand
# for the dynamics, e.g. a bag's parameter hash, leave them out).
POST_PROCESSING_SECTIONS = ("durability",)


@dataclass(frozen=True)
class TyreSideParams:
    """One driven tyre's contact patch."""

    static_wheel_load_n: float = _positive("vertical load on this tyre at rest on level ground")
    peak_slip_ratio: float = _positive("slip ratio at which the force reaches road_mu x load (0 < s <= 1)")


@dataclass(frozen=True)
class TyreRoadParams:
    """Longitudinal tyre-road slip (brush model). Absent = rolling without slip, the
    study's model: the vehicle's mass is then part of the tyre-belt inertia J10."""

    road_mu: float = _friction("peak tyre-road friction coefficient")
    tread_relaxation_length_m: float = _positive("rolled distance over which the tread force follows the slip")
    cg_height_m: float = _nonneg("centre of gravity above the road, for the load transfer (0 = none)")
    wheelbase_m: float = _positive("")
    pitch_frequency_hz: float = _positive("body pitch mode on the suspension: the load transfer follows it")
    pitch_damping_ratio: float = _positive("damping ratio of the pitch mode")
    left: TyreSideParams = None  # type: ignore[assignment]
    right: TyreSideParams = None  # type: ignore[assignment]


ABSORBER_KINDS = ("tuned", "nes_cubic", "nes_lash")


def _optional(default: float, doc: str = "") -> Any:
    """A number a file may leave out (then ``default``)."""
    return field(default=default, metadata={"check": "nonneg", "doc": doc, "optional_key": True})


@dataclass(frozen=True)
class AbsorberParams:
    """A palliative absorber: an inertia of its own on a spring and a damper, attached to
    one of the driveline's inertias. ``tuned``: a tuned torsional vibration absorber (a
    linear spring); ``nes_cubic``: a nonlinear energy sink with a cubic spring (plus an
    optional linear part); ``nes_lash``: a nonlinear energy sink on a spring behind a dead
    band. Its damper is its own (the modal synthesis leaves it alone)."""

    kind: str = _choice(*ABSORBER_KINDS, doc="tuned | nes_cubic | nes_lash")
    at: str = field(metadata={"check": "str", "doc": "the inertia it is attached to, J1 .. J10R"})
    inertia_kg_m2: float = _positive("the absorber's own inertia")
    damping_nm_s_per_rad: float = _nonneg("its damper, between it and the inertia it is attached to")
    stiffness_nm_per_rad: float = _optional(0.0, "tuned: its spring; nes_lash: the contact stiffness; "
                                                 "nes_cubic: the linear part (0: a pure cubic spring)")
    cubic_stiffness_nm_per_rad3: float = _optional(0.0, "nes_cubic: T = k d + k3 d^3")
    half_backlash_deg: float = _optional(0.0, "nes_lash: the dead band's half-width")
    name: str = field(default="", metadata={"internal": True})  # its key in the absorbers section


@dataclass(frozen=True)
class ClutchThermalParams:
    """The clutch as a lumped thermal network, heated by its slip power (absent = the
    study's clutch, whose mu_k does not know temperature). Three bodies: the facings (and
    the plate carrying them), the pressure plate and the flywheel's friction face. Each of
    the two friction interfaces splits its half of the slip power between the facing and
    its metal counterface by effusivity (sqrt(k rho c), the share of two semi-infinite
    bodies in sliding contact); the facings conduct into each counterface; every body
    convects to the ambient air. mu_k(T) (or mu_k(Vs, T)) replaces clutch.mu_kinetic;
    clutch.mu_kinetic_gradient_s_per_m still adds gradient x Vs on top."""

    ambient_c: float = _any("air in the bell housing")
    facing_initial_c: float = _any("facings at the start of the run")
    pressure_plate_initial_c: float = _any("pressure plate at the start")
    flywheel_initial_c: float = _any("flywheel face at the start")
    facing_heat_capacity_j_per_k: float = _positive("facings + cushion segments (m c)")
    pressure_plate_heat_capacity_j_per_k: float = _positive("")
    flywheel_heat_capacity_j_per_k: float = _positive("the flywheel's friction ring")
    facing_effusivity: float = _positive("sqrt(k rho c) of the facing material [W s^0.5 / (m^2 K)]")
    pressure_plate_effusivity: float = _positive("")
    flywheel_effusivity: float = _positive("")
    facing_to_pressure_plate_w_per_k: float = _nonneg("conductance facings -> pressure plate")
    facing_to_flywheel_w_per_k: float = _nonneg("conductance facings -> flywheel face")
    facing_to_ambient_w_per_k: float = _nonneg("convection h A of the facings")
    pressure_plate_to_ambient_w_per_k: float = _nonneg("")
    flywheel_to_ambient_w_per_k: float = _nonneg("")
    temperature_points_c: tuple[float, ...] = _any("facing temperatures of the mu_k table, increasing")
    slip_speed_points_m_s: tuple[float, ...] = _nonneg("sliding speeds of the mu_k table, increasing ([0]: mu_k(T))")
    mu_kinetic_points: tuple[float, ...] = _friction("mu_k at each (temperature, sliding speed), row by row: "
                                                     "for each temperature its value at every sliding speed")


KERB_DIRECTIONS = ("ahead", "behind")


@dataclass(frozen=True)
class KerbParams:
    """A kerb (or any fixed stop) square to the car that both driven wheels meet: on each
    tyre belt a stiff contact that only pushes (a spring, and a damper acting only while
    the contact is being compressed). Absent = no kerb. The impact scenarios
    (impact_forward_stop, impact_reverse) set it from their own kerb_* keys."""

    distance_m: float = _nonneg("gap between the tyres and the kerb at the start, along the road")
    direction: str = _choice(*KERB_DIRECTIONS, doc="ahead: met driving forwards; behind: met reversing")
    stiffness_n_per_m: float = _positive("contact stiffness at the tyre (carcass and rim against the kerb edge)")
    damping_n_s_per_m: float = _nonneg("contact damper, acting only while the contact is compressed")


@dataclass(frozen=True)
class VehicleModel:
    """The whole parameter set."""

    name: str = field(metadata={"check": "str"})
    engine: EngineParams = None  # type: ignore[assignment]
    clutch: ClutchParams = None  # type: ignore[assignment]
    damper: DamperParams = None  # type: ignore[assignment]
    gearbox: GearboxParams = None  # type: ignore[assignment]
    final_drive: FinalDriveParams = None  # type: ignore[assignment]
    left: SideParams = None  # type: ignore[assignment]
    right: SideParams = None  # type: ignore[assignment]
    vehicle: VehicleParams = None  # type: ignore[assignment]
    damping: DampingParams = None  # type: ignore[assignment]
    # optional in a file: absent = the reference vehicle's section (files made before it existed)
    durability: DurabilityParams = field(default=None, metadata={"optional_section": "reference"})  # type: ignore[assignment]
    # optional section: absent (or null) = no contact-patch slip; to_dict() leaves it out
    # then, so a no-slip set keeps the fingerprint it had before the section existed
    tyre_road: TyreRoadParams | None = field(default=None, metadata={"optional_section": "absent"})
    # optional section, a mapping name -> absorber (absent: none; the fingerprint as before)
    absorbers: tuple[AbsorberParams, ...] | None = field(default=None, metadata={"optional_section": "absent",
                                                                                 "keyed": True})
    # optional section: absent = the clutch knows no temperature (sim_core.thermal adds the reference's)
    clutch_thermal: ClutchThermalParams | None = field(default=None, metadata={"optional_section": "absent"})
    # optional section: absent = no kerb (the impact scenarios add one)
    kerb: KerbParams | None = field(default=None, metadata={"optional_section": "absent"})
    source: str = field(default="<memory>", compare=False, metadata={"internal": True})

    # -- derived quantities -------------------------------------------------------
    @property
    def clutch_effective_radius_m(self) -> float:
        c = self.clutch
        if c.effective_radius_m is not None:
            return c.effective_radius_m
        ro, ri = c.facing_outer_radius_m, c.facing_inner_radius_m
        return 2.0 / 3.0 * (ro**3 - ri**3) / (ro**2 - ri**2)  # uniform pressure

    @property
    def overall_first_ratio(self) -> float:
        return self.gearbox.first_gear_ratio * self.final_drive.ratio

    def replace(self, overrides: Mapping[str, Any]) -> "VehicleModel":
        """A copy with dotted-key overrides applied and validated again."""
        heads = {key.partition(".")[0] for key in overrides}
        if all("." in key for key in overrides) and all(_plain_section(self, h) for h in heads):
            # only the sections touched are taken apart and built again (the same checks and
            # messages; the rest is the same objects): a sweep variant's replace() cost a
            # third of its time deep-copying the untouched sections
            return _rebuilt(self, overrides, heads)
        return _rebuilt(self, overrides, None)


def _rebuilt(model: VehicleModel, overrides: Mapping[str, Any], sections: set[str] | None) -> VehicleModel:
    """``model`` with ``overrides`` applied to its plain form, built and checked again: only
    the named ``sections`` (None: the whole parameter set, as loading a file does)."""
    raw = to_dict(model) if sections is None else {h: to_dict(getattr(model, h)) for h in sections}
    for key, value in overrides.items():
        _set_dotted(raw, key, value, model.source)
    if sections is None:
        return from_dict(raw, source=model.source)
    new = dataclasses.replace(model, **{h: _build(type(getattr(model, h)), raw[h], h + ".", model.source)
                                        for h in sections})
    _check_relations(new, model.source)
    return new


# --- loading --------------------------------------------------------------------------
def reference_vehicle_path() -> Path:
    return Path(str(resources.files("sim_core") / "data" / REFERENCE_VEHICLE))


def builtin_params_path(name: str) -> Path:
    """The file of a built-in parameter set by name (``measured_car``)."""
    return Path(str(resources.files("sim_core") / "data" / f"{name}.yaml"))


def builtin_params() -> list[str]:
    """Names of the built-in parameter sets (the YAML files in sim_core/data)."""
    folder = resources.files("sim_core") / "data"
    return sorted(Path(str(f)).stem for f in folder.iterdir() if str(f).endswith(".yaml"))


def resolve_params_path(path: str | Path | None) -> Path:
    """A file path, or a built-in set's name (no suffix, no such file here)."""
    if path is None:
        return reference_vehicle_path()
    p = Path(path)
    if p.exists() or p.suffix or len(p.parts) > 1:
        return p
    if str(path) in builtin_params():
        return builtin_params_path(str(path))
    raise ParameterError(f"{path}: no such parameter file and no built-in parameter set of that name "
                         f"(built in: {', '.join(builtin_params())})")


def load_params(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> VehicleModel:
    """Load and validate a parameter file or a built-in set by name (None = the
    built-in reference vehicle)."""
    from .userfiles import load_yaml, read_text

    p = resolve_params_path(path)
    text = read_text(p, "parameter file")
    if p.suffix.lower() == ".toml":
        try:
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"{p}: not valid TOML: {exc}") from None
        except RecursionError:
            raise ParameterError(f"{p}: TOML nested too deeply") from None
    else:
        raw = load_yaml(text, str(p))
    if not isinstance(raw, dict):
        raise ParameterError(f"{p}: top level must be a mapping of sections")
    raw = dict(_with_optional_sections(raw))
    overrides = dict(overrides or {})
    try:
        for key, value in overrides.items():
            _set_dotted(raw, key, value, str(p))
        return from_dict(raw, source=str(p))
    except ParameterError as exc:
        raise _blame_override(exc, overrides, p) from None


def with_overrides(params: VehicleModel, overrides: Mapping[str, Any]) -> VehicleModel:
    """``params.replace(overrides)`` for --set values: an error names the --set argument."""
    try:
        return params.replace(overrides)
    except ParameterError as exc:
        raise _blame_override(exc, overrides, Path(params.source)) from None


def _blame_override(exc: ParameterError, overrides: Mapping[str, Any], file: Path) -> ParameterError:
    """An error caused by a --set value names that --set argument, not the file."""
    from .userfiles import short

    for key, value in overrides.items():
        if exc.key is not None and (exc.key == key or exc.key.startswith(key + "[")):
            return ParameterError(f"--set {key}={short(value)}: {exc.why}", key=key, why=exc.why)
    for key, value in overrides.items():  # a relation between keys, one of them overridden
        if exc.key is not None and key in exc.why:
            return ParameterError(f"--set {key}={short(value)}: {exc.key}: {exc.why} (parameters from {file})",
                                  key=key, why=exc.why)
    return exc


def parse_override(text: str) -> tuple[str, Any]:
    """'clutch.mu_static=0.3' -> ('clutch.mu_static', 0.3).

    The value is parsed as YAML (lists, null, true/false), and text that Python reads
    as a float is a float: YAML 1.1 wants ``1.0e+30`` where Python takes ``1e30``."""
    from .userfiles import load_yaml, short

    if "=" not in text:
        raise ParameterError(f"--set {short(text)}: expected dotted.key=value")
    key, value = text.split("=", 1)
    key = key.strip()
    if not key:
        raise ParameterError(f"--set {short(text)}: no key before '='")
    try:
        parsed = load_yaml(value, f"--set {key}")
    except ParameterError as exc:
        if "not valid YAML" not in str(exc):
            raise
        parsed = value
    if isinstance(parsed, str):
        try:
            parsed = float(parsed)
        except ValueError:
            pass
    return key, parsed


_ABSENT_SECTIONS = {f.name for f in dataclasses.fields(VehicleModel) if f.metadata.get("optional_section") == "absent"}


def _set_dotted(raw: dict, key: str, value: Any, source: str) -> None:
    parts = key.split(".")
    node = raw
    for i, part in enumerate(parts[:-1]):
        nxt = node.get(part) if isinstance(node, dict) else None
        if not isinstance(nxt, dict):
            why = f"no section {'.'.join(parts[: i + 1])!r} in {source}"
            raise ParameterError(f"{source}: override {key!r}: {why}", key=key, why=why)
        node = nxt
    if parts[-1] not in node and not (len(parts) == 1 and key in _ABSENT_SECTIONS):  # a whole optional section
        why = f"unknown key (no {key!r} in {source})"
        raise ParameterError(f"{source}: override {key!r}: {why}", key=key, why=why)
    node[parts[-1]] = value


_SECTION_FIELDS = {f.name: f for f in dataclasses.fields(VehicleModel)}


def _plain_section(model: VehicleModel, name: str) -> bool:
    """Whether ``name`` is a section of the parameter set that holds one record now (not a
    keyed one, not an absent optional one): replace() can rebuild it on its own."""
    f = _SECTION_FIELDS.get(name)
    return (f is not None and not f.metadata.get("internal") and not f.metadata.get("keyed")
            and dataclasses.is_dataclass(getattr(model, name)))


def to_dict(obj: Any) -> dict:
    return copy.deepcopy(_plain(obj))  # one copy of the whole tree (a copy per level cost a sweep variant 1 ms)


def _plain(obj: Any) -> dict:
    out = {}
    for f in dataclasses.fields(obj):
        if f.metadata.get("internal"):
            continue
        v = getattr(obj, f.name)
        if v is None and f.metadata.get("optional_section"):
            continue
        if f.metadata.get("keyed"):  # a tuple of records kept in the file as a mapping by name
            out[f.name] = {item.name: _plain(item) for item in v}
        elif dataclasses.is_dataclass(v):
            out[f.name] = _plain(v)
        elif isinstance(v, tuple):
            out[f.name] = list(v)
        else:
            out[f.name] = v
    return out


def dynamics_dict(params: VehicleModel) -> dict:
    """The parameters that set the simulated dynamics: :func:`to_dict` without the
    post-processing sections."""
    return {k: v for k, v in to_dict(params).items() if k not in POST_PROCESSING_SECTIONS}


def from_dict(raw: Mapping[str, Any], source: str = "<memory>") -> VehicleModel:
    raw = _with_optional_sections(raw)
    model = _build(VehicleModel, raw, "", source)
    _check_relations(model, source)
    return dataclasses.replace(model, source=source)


def _with_optional_sections(raw: Mapping[str, Any]) -> Mapping[str, Any]:
    """Fill an absent optional section from the reference vehicle file."""
    if not isinstance(raw, Mapping):
        return raw
    missing = [f.name for f in dataclasses.fields(VehicleModel)
               if f.metadata.get("optional_section") == "reference" and f.name not in raw]
    if not missing:
        return raw
    import yaml  # the built-in file: trusted, plain YAML

    reference = yaml.safe_load(reference_vehicle_path().read_text())
    return {**raw, **{name: copy.deepcopy(reference[name]) for name in missing}}


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    """typing.get_type_hints of a parameter dataclass, once per class: it evaluates every
    annotation string again on each call (60 % of a sweep variant's replace())."""
    return typing.get_type_hints(cls)


def _build(cls: type, raw: Any, prefix: str, source: str) -> Any:
    where = prefix.rstrip(".") or "top level"
    if not isinstance(raw, Mapping):
        raise _bad(source, where, f"expected a mapping, got {type(raw).__name__}")
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        name = unknown[0] if isinstance(unknown[0], str) and len(unknown[0]) <= 80 else short(unknown[0])
        raise ParameterError(f"{source}: unknown key {prefix}{name}", key=f"{prefix}{name}", why="unknown key")
    values = {}
    for name, f in fields.items():
        key = prefix + name
        hint = hints[name]
        if f.metadata.get("optional_section") == "absent":
            if raw.get(name) is None:
                values[name] = None
                continue
            hint = next(h for h in typing.get_args(hint) if h is not type(None))
        if name not in raw:
            if f.metadata.get("optional_key"):
                values[name] = f.default
                continue
            raise ParameterError(f"{source}: missing key {key}", key=key, why="missing key")
        if f.metadata.get("keyed"):
            values[name] = _build_keyed(typing.get_args(hint)[0], raw[name], key, source)
        elif dataclasses.is_dataclass(hint):
            values[name] = _build(hint, raw[name], key + ".", source)
        else:
            values[name] = _convert(hint, raw[name], f.metadata, key, source)
    return cls(**values)


def _build_keyed(cls: type, raw: Any, key: str, source: str) -> tuple:
    """A mapping name -> record (e.g. absorbers: {tva_input: {...}}) as a tuple of records
    that carry their names; a name is lower case letters, digits and underscores."""
    if not isinstance(raw, Mapping):
        raise _bad(source, key, f"expected a mapping of names to entries, got {type(raw).__name__}")
    out = []
    for name, entry in raw.items():
        if not (isinstance(name, str) and name[:1].isalpha() and name.islower() and len(name) <= 40
                and all(c.isalnum() or c == "_" for c in name)):
            raise _bad(source, f"{key}.{short(name)}", "a name is lower-case letters, digits and _, "
                                                       "starting with a letter (at most 40)")
        out.append(dataclasses.replace(_build(cls, entry, f"{key}.{name}.", source), name=name))
    return tuple(out)


def _convert(hint: Any, value: Any, meta: Mapping[str, Any], key: str, source: str) -> Any:
    check = meta.get("check", "finite")
    if check in ("str", "choice"):
        if not isinstance(value, str):
            raise _bad(source, key, f"expected text, got {short(value)}")
        allowed = meta.get("allowed")
        if allowed and value not in allowed:
            raise _bad(source, key, f"must be one of {', '.join(allowed)}, got {short(value)}")
        return value
    optional = type(None) in typing.get_args(hint)
    if value is None:
        if optional:
            return None
        raise _bad(source, key, "a value is required (got null)")
    origin = typing.get_origin(hint)
    if origin is tuple:
        if not isinstance(value, Sequence) or isinstance(value, str) or len(value) == 0:
            raise _bad(source, key, f"expected a non-empty list of numbers, got {short(value)}")
        return tuple(_within(meta, _number(v, check, f"{key}[{i}]", source), v, f"{key}[{i}]", source)
                     for i, v in enumerate(value))
    is_int = hint is int or int in typing.get_args(hint) and float not in typing.get_args(hint)
    number = _within(meta, _number(value, check, key, source), value, key, source)
    if is_int:
        if number != int(number):
            raise _bad(source, key, f"expected a whole number, got {short(value)}")
        return int(number)
    return number


def _within(meta: Mapping[str, Any], number: float, value: Any, key: str, source: str) -> float:
    if "within" in meta:  # physically absurd beyond, though it would still simulate
        lo, hi, why = meta["within"]
        if not lo <= number <= hi:
            raise _bad(source, key, f"must be within {lo:g}..{hi:g} ({why}), got {short(number)}")
    return number


def _number(value: Any, check: str, key: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _bad(source, key, f"expected a number, got {short(value)}")
    try:
        v = float(value)
    except OverflowError:  # an integer of hundreds of digits
        v = math.inf
    if not math.isfinite(v):
        raise _bad(source, key, f"must be finite, got {short(value)}")
    if check == "positive" and not v > 0:
        raise _bad(source, key, f"must be > 0, got {short(value)}")
    if check == "nonneg" and v < 0:
        raise _bad(source, key, f"must be >= 0, got {short(value)}")
    if check == "unit" and not 0.0 <= v <= 1.0:
        raise _bad(source, key, f"must be within 0..1, got {short(value)}")
    return v


def scenario_run_ignores(key: str) -> str | None:
    """Why an override of ``key`` would change nothing in a scenario run (simulate, sweeps,
    durability, studies: the scenario sets that parameter), or None."""
    parts = key.split(".")
    cls: Any = VehicleModel
    for i, part in enumerate(parts):
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if part not in fields:
            return None
        if i == len(parts) - 1:
            by = fields[part].metadata.get("scenario_sets")
            return None if by is None else (
                f"has no effect in a scenario run: the scenario's {by} sets {key} (max_clamp_load_n / {by}); "
                f"change {by} in the scenario instead (in a sweep: scenario_set or scenario.{by})")
        cls = typing.get_type_hints(cls).get(part)
        if not dataclasses.is_dataclass(cls):
            return None
    return None


def refuse_scenario_set_override(key: str, value: Any) -> None:
    """A --set a scenario run would ignore silently: one clear error instead."""
    why = scenario_run_ignores(key)
    if why is not None:
        raise ParameterError(f"--set {key}={short(value)}: {why}", key=key, why=why)


def _check_relations(m: VehicleModel, source: str) -> None:
    """Checks that involve more than one key."""

    def fail(key: str, why: str) -> None:
        raise _bad(source, key, why)

    c = m.clutch
    if c.mu_static < c.mu_kinetic:
        fail("clutch.mu_static", f"must be >= clutch.mu_kinetic ({c.mu_static} < {c.mu_kinetic})")
    if c.facing_inner_radius_m >= c.facing_outer_radius_m:
        fail("clutch.facing_inner_radius_m", "must be smaller than clutch.facing_outer_radius_m")
    if c.effective_radius_m is not None and not (
            c.facing_inner_radius_m <= c.effective_radius_m <= c.facing_outer_radius_m):
        fail("clutch.effective_radius_m", f"must lie between the facing radii ({c.facing_inner_radius_m:g} .. "
                                          f"{c.facing_outer_radius_m:g} m), got {c.effective_radius_m:g}")
    # mu_k(Vs) = mu_kinetic + gradient x Vs is clamped at 0 in the kernel: a gradient that
    # reaches 0 below idle slip gives a clutch without friction and every peak 0, silently
    idle_slip_m_s = m.engine.idle_speed_rpm * math.pi / 30 * m.clutch_effective_radius_m
    if c.mu_kinetic + c.mu_kinetic_gradient_s_per_m * idle_slip_m_s <= 0:
        zero_at = -c.mu_kinetic / c.mu_kinetic_gradient_s_per_m
        fail("clutch.mu_kinetic_gradient_s_per_m",
             f"mu_k = mu_kinetic + gradient x sliding speed falls to 0 at {zero_at:.3g} m/s, below the "
             f"{idle_slip_m_s:.3g} m/s of the engine at idle against a standing plate: a clutch without "
             f"friction (must be > {-c.mu_kinetic / idle_slip_m_s:.4g} s/m; the study's are +-0.005 s/m), "
             f"got {c.mu_kinetic_gradient_s_per_m:g}")
    r = c.release
    if len(r.pedal_points) != len(r.clamp_fraction_points) or len(r.pedal_points) < 2:
        fail("clutch.release.pedal_points", "needs >= 2 points and as many as clamp_fraction_points")
    if any(b <= a for a, b in zip(r.pedal_points, r.pedal_points[1:])):
        fail("clutch.release.pedal_points", "must be strictly increasing")
    e = m.engine
    if len(e.full_load_speed_rpm) != len(e.full_load_torque_nm) or len(e.full_load_speed_rpm) < 2:
        fail("engine.full_load_speed_rpm", "needs >= 2 points and as many as full_load_torque_nm")
    if any(b <= a for a, b in zip(e.full_load_speed_rpm, e.full_load_speed_rpm[1:])):
        fail("engine.full_load_speed_rpm", "must be strictly increasing")
    # the net full-load torque (the curve is gross: the kernel subtracts the friction); as
    # sim_core.reserve.engine_max_torque_nm, which the torque reserve is counted against
    net = [tq - (e.friction_torque_nm + e.friction_nm_per_rad_s * n * math.pi / 30)
           for n, tq in zip(e.full_load_speed_rpm, e.full_load_torque_nm)]
    if max(net) <= 0:
        fail("engine.full_load_torque_nm", f"minus engine.friction_torque_nm and friction_nm_per_rad_s, the "
                                           f"engine makes no net torque at full load anywhere (best {max(net):.4g} "
                                           f"N m): an engine that cannot drive")
    d = m.damper
    for side in ("drive", "coast"):
        k = getattr(d, f"{side}_stage_stiffness_nm_per_deg")
        ends = getattr(d, f"{side}_stage_end_deg")
        if len(k) != len(ends):
            fail(f"damper.{side}_stage_end_deg", f"needs one end angle per stage ({len(ends)} vs {len(k)})")
        if any(b <= a for a, b in zip(ends, ends[1:])):
            fail(f"damper.{side}_stage_end_deg", "must be strictly increasing")
    if d.linearise_stage >= len(d.drive_stage_stiffness_nm_per_deg):
        fail("damper.linearise_stage", "is not a drive stage index")
    th = m.clutch_thermal
    if th is not None:
        key = "clutch_thermal."
        for name in ("temperature_points_c", "slip_speed_points_m_s"):
            pts = getattr(th, name)
            if any(b <= a for a, b in zip(pts, pts[1:])):
                fail(key + name, "must be strictly increasing")
        for name in ("ambient_c", "facing_initial_c", "pressure_plate_initial_c", "flywheel_initial_c"):
            if not -60.0 <= getattr(th, name) <= 800.0:  # a car's clutch, from arctic cold to past burning
                fail(key + name, f"must be within -60..800 C, got {getattr(th, name):g}")
        n = len(th.temperature_points_c) * len(th.slip_speed_points_m_s)
        if len(th.mu_kinetic_points) != n:
            fail(key + "mu_kinetic_points", f"needs one value per (temperature, sliding speed): "
                                            f"{len(th.temperature_points_c)} x {len(th.slip_speed_points_m_s)} = {n}, "
                                            f"got {len(th.mu_kinetic_points)}")
        if min(th.mu_kinetic_points) > c.mu_static:
            fail(key + "mu_kinetic_points", f"every mu_k is above clutch.mu_static ({c.mu_static:g})")
    if m.kerb is not None and m.tyre_road is not None:
        fail("kerb", "a kerb acts on the tyre belts, which carry the vehicle's mass only without tyre slip: "
                     "drop the tyre_road section for an impact run")
    if m.tyre_road is not None:
        for side in ("left", "right"):
            if getattr(m.tyre_road, side).peak_slip_ratio > 1.0:
                fail(f"tyre_road.{side}.peak_slip_ratio", "must be <= 1 (a slip ratio)")
    for a in m.absorbers or ():
        _check_absorber(a, fail)


def _check_absorber(a: AbsorberParams, fail) -> None:
    from .description import FWD_INERTIAS  # the inertias an absorber can be attached to

    key = f"absorbers.{a.name}"
    names = [n for n, _ in FWD_INERTIAS]
    if a.at not in names:
        fail(f"{key}.at", f"no inertia {short(a.at)} to attach it to (have: {', '.join(names)})")
    needs = {"tuned": ("stiffness_nm_per_rad",), "nes_cubic": ("cubic_stiffness_nm_per_rad3",),
             "nes_lash": ("stiffness_nm_per_rad", "half_backlash_deg")}[a.kind]
    for k in needs:
        if not getattr(a, k) > 0:
            fail(f"{key}.{k}", f"a {a.kind} absorber needs it > 0")
    for k in ("cubic_stiffness_nm_per_rad3", "half_backlash_deg"):
        if k not in needs and getattr(a, k) != 0:
            fail(f"{key}.{k}", f"does not apply to a {a.kind} absorber (leave it out)")
