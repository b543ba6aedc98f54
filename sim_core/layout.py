"""Where everything of a description lives in the compiled kernels' arrays: the state
vector, the packed parameter vector, the record row and its channel names.

All of it follows from the description (:mod:`description`); nothing here is written per
element by hand. For the reference driveline:

    state  x: angles phi_i (13), speeds omega_i (13), then each element's own states in
              element order: engine (speed-governor integral, engine work), clutch (slip
              loss), the couplings' shared damper loss, road (road-load work; with tyre
              slip also the half-masses' speeds, tread deflections, load transfer and its
              rate, contact work)
    params p: each special element's numbers (engine, clutch, road), 1/J per inertia, each
              coupling's block (ratio, its law's numbers), then the tables (xs, ys)
    record:   time, angle / speed / net torque per inertia, torque / deflection per
              coupling, the clutch's, the engine's, the energies, the road's channels

The fixed parts of the compiled kernels (discrete state ``z``, inputs ``u``) are here too,
and the reference driveline's names (``INERTIAS``, ``ELEMENTS``, ...), derived from its
description, for code that reads the reference layout.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .description import GEARS, Description, structure  # noqa: F401  (GEARS: re-exported)

# ---- discrete state z (updated once per step, held through the RK4 stages) ----------------
Z_CLAMP = 0  # clamp load [N]
Z_STUCK = 1  # 1.0 when the clutch is in the stick window carrying <= static capacity
Z_LOCK_T = 2  # time of the latest slip -> stick transition [s] (-1 = never)
Z_BREAKAWAY = 3  # stick -> slip transitions after the first lock-up
Z_NREC = 4  # rows written to the record buffer
Z_DIVERGED = 5  # 1.0 once the state is no longer finite
N_Z = 6

# ---- inputs u ---------------------------------------------------------------------------------
U_PEDAL = 0  # 0..1, 1 = pedal fully down (clutch open)
U_THROTTLE = 1  # 0..1
N_U = 2

# what each special law records per evaluation (the aux outputs) and as channels
CLUTCH_AUX = ("clutch", "slip", "capk", "caps", "stuck")
ENGINE_AUX = ("te", "thr", "tdrv")
CONTACT_AUX = ("fx_l", "fx_r", "kappa_l", "kappa_r", "fz_l", "fz_r")
CLUTCH_CHANNELS = ("clutch_torque_nm", "clutch_slip_rad_s", "clutch_capacity_kinetic_nm",
                   "clutch_capacity_static_nm", "clutch_stuck", "clamp_load_n")
ENGINE_CHANNELS = ("engine_torque_nm", "throttle_effective", "engine_torque_driver_nm")
ROAD_CHANNELS = ("vehicle_speed_lh_m_s", "vehicle_speed_rh_m_s", "tyre_force_lh_n", "tyre_force_rh_n",
                 "slip_ratio_lh", "slip_ratio_rh", "wheel_load_lh_n", "wheel_load_rh_n", "energy_tyre_contact_j")
CONTACT_STATES = ("vehicle_speed_lh", "vehicle_speed_rh", "tread_lh", "tread_rh", "load_transfer",
                  "load_transfer_rate", "energy_tyre_contact_j")
SHARED_LOSS = "energy_damping_j"
# the clutch's thermal network: temperature rises over the initial ones [K], heat to ambient
THERMAL_STATES = ("rise_facing", "rise_pressure_plate", "rise_flywheel", "energy_clutch_ambient_j")
THERMAL_CHANNELS = ("clutch_temperature_facing_c", "clutch_temperature_pressure_plate_c",
                    "clutch_temperature_flywheel_c")


@dataclass(frozen=True)
class Layout:
    """The array layout of one description's topology (numbers apart: two parameter sets
    of one topology share a layout and the compiled kernels)."""

    key: tuple
    inertia_names: tuple[str, ...]
    coupling_names: tuple[str, ...]
    states: tuple[str, ...]  # state names, x order
    params: tuple[str, ...]  # scalar parameter names, p order up to the tables ("element.value")
    tables: tuple[str, ...]  # "element.table", in p order after the scalars
    channels: tuple[str, ...]  # record columns
    aux: tuple[str, ...]  # per-evaluation outputs of the special laws ("clutch.slip")
    peak_rows: tuple[str, ...]  # coupling names, then "clutch"
    road_law: str

    @property
    def n_dof(self) -> int:
        return len(self.inertia_names)

    @property
    def n_x(self) -> int:
        return len(self.states)

    @property
    def n_ch(self) -> int:
        return len(self.channels)

    @property
    def n_couplings(self) -> int:
        return len(self.coupling_names)

    @property
    def p_tables(self) -> int:
        return len(self.params)

    def state(self, name: str) -> int:
        return self.states.index(name)

    def param(self, name: str) -> int:
        return self.params.index(name)

    def channel(self, name: str) -> int:
        try:
            return self.channels.index(name)
        except ValueError:
            raise KeyError(f"no channel {name!r} (have: {', '.join(self.channels)})") from None

    @functools.cached_property  # once per layout (a frozen dataclass keeps it in its __dict__)
    def series_channels(self) -> tuple[str, ...]:
        """The channels a run's outputs are read off (time, speeds, coupling torques, energies,
        clutch temperatures), in record order: what a sweep records (``Simulator(...,
        record_channels="series")``; the generated ``record`` writes only these into a buffer
        of this width)."""
        return tuple(c for c in self.channels if c == "time_s" or c.startswith(("speed_", "torque_", "energy_"))
                     or c.startswith("clutch_temperature_"))

    def aux_index(self, name: str) -> int:
        return self.aux.index(name)

    def coupling(self, name: str) -> int:
        return self.coupling_names.index(name)

    @property
    def loss_states(self) -> tuple[str, ...]:
        """The energy accumulators of losses (damper and own-loss channels, not engine work)."""
        return tuple(s for s in self.states if s.startswith("energy_") and s != "energy_engine_j")


def coupling_block(e) -> tuple[str, ...]:
    """The parameter names of a coupling's block: its ratio, its law's numbers, and for a
    law with a table its stop stiffness and the table's point count."""
    law = e.coupling_law
    names = ("ratio",) + law.params
    if law.table:
        names += ("stop_stiffness_nm_per_rad", "table_n")
    return names


SPECIAL_TABLES = {"engine": ("full_load",), "clutch": ("release",), "thermal": ("axes", "mu")}


def _scalar_names(e) -> tuple[str, ...]:
    """A special element's scalar parameters (its values without its tables), then the
    point count of each table."""
    tables = SPECIAL_TABLES.get(e.law, ())
    return tuple(k for k in e.values if k not in tables) + tuple(f"{t}_n" for t in tables)


_LAYOUTS: dict[tuple, Layout] = {}


def layout_of(desc: Description) -> Layout:
    """The layout of a description (one per topology)."""
    key = desc.key()
    lay = _LAYOUTS.get(key)
    if lay is None:
        lay = _LAYOUTS[key] = _make_layout(desc, key)
    return lay


def _make_layout(desc: Description, key: tuple) -> Layout:
    names = desc.inertia_names
    n = desc.n_dof
    states = [f"angle_{j}" for j in names] + [f"speed_{j}" for j in names]
    params: list[str] = []
    tables: list[str] = []
    shared = False
    for e in desc.elements:
        if e.law == "engine":
            states += ["governor", "energy_engine_j"]
        elif e.law == "clutch":
            states += ["energy_clutch_slip_j"]
        elif e.is_coupling:
            if e.own_loss:
                states.append(f"energy_{e.name}_j")
            elif not shared:
                states.append(SHARED_LOSS)
                shared = True
        elif e.law in ("road", "tyre_road"):
            states.append("energy_road_j")
        elif e.law == "thermal":
            states += list(THERMAL_STATES)
    road = desc.road
    if road.law == "tyre_road":
        states += list(CONTACT_STATES)
    for e in desc.elements:  # the special elements' scalars first, then 1/J, then the couplings' blocks
        if not e.is_coupling:
            params += [f"{e.name}.{k}" for k in _scalar_names(e)]
            tables += [f"{e.name}.{t}" for t in SPECIAL_TABLES.get(e.law, ())]
    params += [f"inv_j.{j}" for j in names]
    for e in desc.couplings:
        params += [f"{e.name}.{k}" for k in coupling_block(e)]
        if e.coupling_law.table:
            tables.append(f"{e.name}.table")
    cs = desc.couplings
    channels = ["time_s"] + [f"angle_{j}_rad" for j in names] + [f"speed_{j}_rad_s" for j in names]
    channels += [f"net_torque_{j}_nm" for j in names]
    channels += [f"torque_{e.name}_nm" for e in cs] + [f"deflection_{e.name}_rad" for e in cs]
    channels += list(CLUTCH_CHANNELS) + list(ENGINE_CHANNELS)
    channels += [s for s in states[2 * n:] if s.startswith("energy_") and s != "energy_tyre_contact_j"]
    channels += list(ROAD_CHANNELS)
    if desc.thermal is not None:
        channels += list(THERMAL_CHANNELS)
    aux = [f"clutch.{a}" for a in CLUTCH_AUX] + [f"engine.{a}" for a in ENGINE_AUX]
    if road.law == "tyre_road":
        aux += [f"road.{a}" for a in CONTACT_AUX]
    return Layout(key, names, tuple(e.name for e in cs), tuple(states), tuple(params), tuple(tables),
                  tuple(channels), tuple(aux), tuple(e.name for e in cs) + ("clutch",), road.law)


def pack(desc: Description, lay: Layout, *, governor_rad_s: float | None = None,
         clamp_rate_n_per_s: float | None = None) -> np.ndarray:
    """The flat parameter vector the compiled kernels read (one float64 array: a single
    array argument keeps reference counting out of the hot loop). ``governor_rad_s``,
    ``clamp_rate_n_per_s``: the engine management's set-point and the clamp-load rate of
    this run (None: the parameter set's rev limit and release rate)."""
    values: dict[str, float] = {}
    tables: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for e in desc.elements:
        if e.is_coupling:
            v = {"ratio": e.ratio, **e.values}
            if e.coupling_law.table:
                xs, ys = v["table"]
                tables[f"{e.name}.table"] = (xs, ys)
                v["table_n"] = len(xs)
            for k in coupling_block(e):
                values[f"{e.name}.{k}"] = v[k]
        else:
            for k, v in e.values.items():
                if k in SPECIAL_TABLES.get(e.law, ()):
                    tables[f"{e.name}.{k}"] = v
                    values[f"{e.name}.{k}_n"] = len(v[0])
                else:
                    values[f"{e.name}.{k}"] = v
    for j in desc.inertias:
        values[f"inv_j.{j.name}"] = 1.0 / j.inertia_kg_m2
    if governor_rad_s is not None:
        values["engine.governor_rad_s"] = governor_rad_s
    if clamp_rate_n_per_s is not None:
        values["clutch.rate_n_per_s"] = clamp_rate_n_per_s
    parts = [np.array([values[k] for k in lay.params], dtype=np.float64)]
    for t in lay.tables:
        xs, ys = tables[t]
        parts += [np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)]
    return np.ascontiguousarray(np.concatenate(parts), dtype=np.float64)


def table_offsets(lay: Layout, p: np.ndarray) -> dict[str, tuple[int, int]]:
    """(offset, point count) of each table in a packed vector."""
    out = {}
    o = lay.p_tables
    for t in lay.tables:
        n = int(p[lay.param(f"{t}_n")])
        out[t] = (o, n)
        o += 2 * n
    return out


# ---- the reference driveline's names (its description, for code that reads that layout) -------
def _reference():
    from .params import load_params

    return structure(load_params())


_REF = _reference()
INERTIAS = _REF.inertia_names
INERTIA_NAMES = {j.name: j.description for j in _REF.inertias}
N_DOF = len(INERTIAS)
ELEMENTS = _REF.couplings  # the couplings: element torques, deflections, peaks
N_ELEM = len(ELEMENTS)
ELEMENT_INDEX = {e.name: i for i, e in enumerate(ELEMENTS)}
DAMPER = ELEMENT_INDEX["clutch_damper"]
SHAFT_L = ELEMENT_INDEX["driveshaft_lh"]
SHAFT_R = ELEMENT_INDEX["driveshaft_rh"]
TYRE_ELEMENTS = tuple(i for i, e in enumerate(ELEMENTS) if e.tyre)
