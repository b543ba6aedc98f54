"""The compiled kernels of a description, generated as unrolled source.

For each topology (:meth:`Description.key`: inertias, elements and their laws, no numbers)
this module writes Python source that numba compiles: the right-hand side, written out
per element and per inertia as one would by hand (every read before any write, no index
loops, the state in registers: about 4x faster than a loop over the elements, measured in
docs/performance.md), the record row, and the fast integrator's per-element Newton terms;
then it copies the integrators' drivers (``kernel.py``, ``implicit.py``, ``vector.py``,
written once for any description) into the same file. Each line of generated code that
belongs to an element names it in a comment, so a traceback or a profile points at an
element of the description.

The files go into the content-keyed kernel cache (:mod:`jitcache`), named by a digest of
their source, and are loaded as modules registered in ``sys.modules`` under that name, so
numba's cache of their compiled functions is found by the next process
(/work/shared/notes/generated-kernels.md). A changed description or law changes the
source, hence the name: a stale file is never picked up. They are never in git.
"""
from __future__ import annotations

import ast
import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from types import ModuleType

from .description import GROUND, Description, Element
from .jitcache import SOURCES_HASH, cache_dir
from .laws import THERMAL_PARAMS
from .layout import CONTACT_STATES, SHARED_LOSS, THERMAL_CHANNELS, THERMAL_STATES, Layout, layout_of

JIT = '@njit(cache=True, error_model="numpy", _nrt=False)'
# the fast integrator's generated helpers, inlined by numba into the drivers that call them
JIT_INLINE = '@njit(cache=True, inline="always", error_model="numpy", _nrt=False)'
INLINE_PREFIX = "_inl_"  # the fast integrator's copies of the coupling laws, inlined where called


class UnsupportedDescription(ValueError):
    """An integrator cannot take a description (a law it has no form of)."""


# -- names ------------------------------------------------------------------------------------
def _ident(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name).upper()


def constants(desc: Description, lay: Layout) -> dict[str, object]:
    """The names the drivers use, with their values for this description: sizes, the
    inertias and states of the special elements, their parameters' offsets."""
    n = desc.n_dof
    eng, cl, road = desc.engine, desc.clutch, desc.road
    c: dict[str, object] = {
        "N_DOF": n, "N_X": lay.n_x, "NXI": lay.n_x, "N_CPL": lay.n_couplings, "N_AUX": len(lay.aux),
        "N_CH": lay.n_ch, "N_PEAK_ROWS": len(lay.peak_rows), "P_TABLES": lay.p_tables, "X_PHI": 0, "X_W": n,
        "P_INVJ": lay.param(f"inv_j.{desc.inertia_names[0]}"),
        "ENGINE": cl.a, "PLATE": cl.b, "BELT_L": road.a, "BELT_R": road.b, "DRIVEN": eng.b,
        "X_GOV": lay.state("governor"), "X_EN_ENGINE": lay.state("energy_engine_j"),
        "X_EN_SLIP": lay.state("energy_clutch_slip_j"), "X_EN_ROAD": lay.state("energy_road_j"),
        "X_EN_DAMPING": lay.state(SHARED_LOSS) if SHARED_LOSS in lay.states else -1,
        "SLIP": 1 if road.law == "tyre_road" else 0,
    }
    for name in lay.aux:
        el, a = name.split(".")
        c[f"A_{_ident(a)}"] = lay.aux_index(name)
    for e in (eng, cl, road):
        for k in lay.params:
            if k.startswith(e.name + "."):
                c[f"P_{_ident(k)}"] = lay.param(k)
    cs = desc.couplings
    err = [i for i, e in enumerate(cs) if e.error_control]
    c["ERR_CPL"] = tuple(err)
    for key, what in (("ERR_R", "ratio"), ("ERR_K", "stiffness_nm_per_rad"), ("ERR_C", "damping_nm_s_per_rad")):
        c[key] = tuple(lay.param(f"{cs[i].name}.{what}") for i in err)
    c["ERR_A"] = tuple(cs[i].a for i in err)
    c["ERR_B"] = tuple(cs[i].b for i in err)
    return c


def _p(lay: Layout, element: str, value: str) -> str:
    return f"p[{lay.param(f'{element}.{value}')}]"


# -- the scalar right-hand side (RK4, and the fast integrator's recorded rows) -------------------
class Scalar:
    """Emits the scalar right-hand side of a description: per element one line (or a few)."""

    def __init__(self, desc: Description, lay: Layout) -> None:
        self.d, self.lay = desc, lay
        self.cs = desc.couplings
        self.names = desc.inertia_names

    def f(self, i: int) -> str:
        return f"f{i}"

    def w(self, i: int) -> str:
        return f"w{i}"

    def rel(self, e: Element, var) -> str:
        """phi_a - ratio * phi_b (var = self.f) or its rate (var = self.w)."""
        if e.b == GROUND:
            return var(e.a)
        if e.geared:
            return f"{var(e.a)} - r_{e.name} * {var(e.b)}"
        return f"{var(e.a)} - {var(e.b)}"

    def terms(self) -> list[list[str]]:
        """Per inertia, the torques acting on it, in element order ('+t' / '-t')."""
        out: list[list[str]] = [[] for _ in self.names]
        for e in self.d.elements:
            if e.law == "engine":
                out[e.b].append(f"+t_{e.name}")
            elif e.law == "clutch":
                out[e.a].append(f"-t_{e.name}")
                out[e.b].append(f"+t_{e.name}")
            elif e.is_coupling:
                out[e.a].append(f"-t_{e.name}")
                if e.b != GROUND:
                    out[e.b].append(f"+r_{e.name} * t_{e.name}" if e.geared else f"+t_{e.name}")
            elif e.law == "thermal":  # heat, no torque
                continue
            else:  # road: the road's reaction on each belt
                out[e.a].append("-t_road_l")
                out[e.b].append("-t_road_r")
        return out

    @staticmethod
    def total(terms: list[str]) -> str:
        if not terms:
            return "0.0"
        s = terms[0][1:] if terms[0][0] == "+" else terms[0]
        for t in terms[1:]:
            s += f" {t[0]} {t[1:]}"
        return s

    def coupling_inputs(self) -> list[str]:
        """What the couplings' lines read: the angles f_i and speeds w_i, the tables' offsets,
        the gear ratios (``deriv`` and ``coupling_torques`` alike)."""
        d, lay, n = self.d, self.lay, self.d.n_dof
        L = [f"    f{i} = x[{i}]  # {j.name} {j.description}" for i, j in enumerate(d.inertias)]
        L += [f"    w{i} = x[{n + i}]" for i in range(n)]
        L += self.tables()
        L += [f"    r_{e.name} = {_p(lay, e.name, 'ratio')}  # {e.name}: gear ratio, signed" for e in self.cs if e.geared]
        return L

    def tables(self) -> list[str]:
        """Offsets and sizes of the tables, as the packed vector holds them (their sizes are
        numbers of the parameter set, so the offsets are found at run time)."""
        lines = []
        prev = None
        for t in self.lay.tables:
            v = _ident(t).lower()
            o = "P_TABLES" if prev is None else f"o_{prev} + 2 * n_{prev}"
            lines.append(f"    o_{v} = {o}")
            lines.append(f"    n_{v} = int(p[{self.lay.param(t + '_n')}])")
            prev = v
        return lines

    def deriv(self) -> str:
        d, lay = self.d, self.lay
        L = [JIT, "def deriv(x, dx, clamp_n, throttle, p, elem_t, aux):",
             '    """dx/dt at state x with clamp load and throttle held; fills the coupling torques and',
             '    the aux outputs. One line per element, every read before any write."""']
        n = d.n_dof
        L += self.coupling_inputs()
        # couplings: torque on the driving side (spring + damper) and damper power
        for e in self.cs:
            L.append(f"    {self.coupling(e)}  # {e.name}: {e.description}")
        eng, cl, road = d.engine, d.clutch, d.road
        tab = _ident(f"{eng.name}.full_load").lower()
        ep = ", ".join(_p(lay, eng.name, k) for k in (
            "friction_nm", "friction_nm_per_rad_s", "governor_gain_per_rad_s", "governor_rad_s",
            "idle_gain_per_rad_s", "idle_rad_s", "idle_feedforward"))
        gov = lay.state("governor")
        L.append(f"    t_{eng.name}, u_{eng.name}, ug_{eng.name}, td_{eng.name} = engine("
                 f"w{eng.b}, throttle, x[{gov}], interp(w{eng.b}, p, o_{tab}, n_{tab}), {ep})  # {eng.name}")
        terms = self.terms()
        fa = self.total([t for t in terms[cl.a] if t != f"-t_{cl.name}"])
        fb = self.total([t for t in terms[cl.b] if t != f"+t_{cl.name}"])
        cp = ", ".join(_p(lay, cl.name, k) if k != "mu_kinetic" else self.mu_kinetic() for k in (
            "faces_x_radius_m", "mu_static", "mu_kinetic", "mu_kinetic_gradient_s_per_m", "effective_radius_m",
            "stick_window_rad_s", "inertia_a_kg_m2", "inertia_b_kg_m2", "slip_law"))
        L.append(f"    sl_{cl.name} = w{cl.a} - w{cl.b}")
        L += self.thermal_mu("x", f"sl_{cl.name}")
        L.append(f"    t_{cl.name}, st_{cl.name}, ck_{cl.name}, cs_{cl.name} = clutch(sl_{cl.name}, clamp_n, {fa}, "
                 f"{fb}, {cp}, td_{eng.name})  # {cl.name}: {cl.description}")
        L += self.thermal_rates(f"t_{cl.name} * sl_{cl.name}")
        L += self.road_lines(road, dx="dx")
        # equations of motion
        L += [f"    dx[{i}] = w{i}" for i in range(n)]
        for i, ts in enumerate(terms):
            L.append(f"    dx[{n + i}] = ({self.total(ts)}) * p[{lay.param('inv_j.' + self.names[i])}]"
                     f"  # {self.names[i]}")
        L.append(f"    dx[{gov}] = governor_rate(w{eng.b}, x[{gov}], throttle, ug_{eng.name}, "
                 f"{_p(lay, eng.name, 'governor_rad_s')}, {_p(lay, eng.name, 'governor_integral_gain_per_rad')})")
        L.append(f"    dx[{lay.state('energy_engine_j')}] = t_{eng.name} * w{eng.b}")
        L.append(f"    dx[{lay.state('energy_clutch_slip_j')}] = t_{cl.name} * sl_{cl.name}")
        L += self.loss_lines("dx")
        L.append(f"    dx[{lay.state('energy_road_j')}] = road_power")
        L += [f"    elem_t[{i}] = t_{e.name}" for i, e in enumerate(self.cs)]
        aux = {"clutch.clutch": f"t_{cl.name}", "clutch.slip": f"sl_{cl.name}", "clutch.capk": f"ck_{cl.name}",
               "clutch.caps": f"cs_{cl.name}", "clutch.stuck": f"st_{cl.name}", "engine.te": f"t_{eng.name}",
               "engine.thr": f"u_{eng.name}", "engine.tdrv": f"td_{eng.name}"}
        L += [f"    aux[{lay.aux_index(k)}] = {v}" for k, v in aux.items()]
        return "\n".join(L)

    # the thermal clutch (description.thermal_elements): mu_k from its table, its network's rates
    def mu_kinetic(self) -> str:
        """The clutch's mu_k argument: its number, or the thermal network's look-up."""
        th = self.d.thermal
        return _p(self.lay, self.d.clutch.name, "mu_kinetic") if th is None else f"mu_{th.name}"

    def thermal_mu(self, x: str, slip: str) -> list[str]:
        th = self.d.thermal
        if th is None:
            return []
        lay, cl = self.lay, self.d.clutch
        t = _ident(th.name).lower()
        return [f"    mu_{th.name} = interp2({_p(lay, th.name, 'facing_initial_c')} + {x}[{lay.state('rise_facing')}], "
                f"abs({slip}) * {_p(lay, cl.name, 'effective_radius_m')}, p, o_{t}_axes, "
                f"int({_p(lay, th.name, 'n_temperatures')}), int({_p(lay, th.name, 'n_slip_speeds')}), o_{t}_mu)"
                f"  # {th.name}: mu_k(Vs, T) of the facings"]

    def thermal_args(self, x: str, power: str) -> str:
        th, lay = self.d.thermal, self.lay
        rises = ", ".join(f"{x}[{lay.state(s)}]" for s in THERMAL_STATES[:3])
        return f"{rises}, {power}, " + ", ".join(_p(lay, th.name, k) for k in THERMAL_PARAMS)

    def thermal_rates(self, power: str) -> list[str]:
        th, lay = self.d.thermal, self.lay
        if th is None:
            return []
        s = [lay.state(k) for k in THERMAL_STATES]
        return [f"    dtf, dtp, dtw, q_amb = thermal_rates({self.thermal_args('x', power)})  # {th.name}: heated by the slip",
                f"    dx[{s[0]}] = dtf", f"    dx[{s[1]}] = dtp", f"    dx[{s[2]}] = dtw", f"    dx[{s[3]}] = q_amb"]

    def coupling(self, e: Element) -> str:
        law = e.coupling_law
        args = ", ".join(_p(self.lay, e.name, k) for k in law.params)
        d, dv = self.rel(e, self.f), self.rel(e, self.w)
        if law.table:
            t = _ident(f"{e.name}.table").lower()
            spring = f"table_spring({d}, p, o_{t}, n_{t}, {_p(self.lay, e.name, 'stop_stiffness_nm_per_rad')})"
            return f"t_{e.name}, q_{e.name} = {law.torque}({dv}, {spring}, {args})"
        return f"t_{e.name}, q_{e.name} = {law.torque}({d}, {dv}, {args})"

    def loss_lines(self, dx: str) -> list[str]:
        """The damper losses: the shared accumulator (sum in element order) and own ones."""
        lay = self.lay
        shared = [f"q_{e.name}" for e in self.cs if not e.own_loss]
        out = []
        if shared:
            out.append(f"    {dx}[{lay.state(SHARED_LOSS)}] = {' + '.join(shared)}")
        out += [f"    {dx}[{lay.state(f'energy_{e.name}_j')}] = q_{e.name}  # {e.name}" for e in self.cs if e.own_loss]
        return out

    def road_lines(self, road: Element, dx: str) -> list[str]:
        lay = self.lay
        rp = lambda k: _p(lay, road.name, k)  # noqa: E731
        common = f"{rp('headwind_m_s')}, {rp('rolling_n')}, {rp('standstill_m_s')}, {rp('aero_n_per_m2_s2')}, {rp('grade_n')}"
        wl, wr = self.w(road.a), self.w(road.b)
        if road.law == "road":
            return [f"    t_road_l = road_torque({wl}, {rp('tyre_radius_m')}, {common})  # {road.name} LH",
                    f"    t_road_r = road_torque({wr}, {rp('tyre_radius_m')}, {common})  # {road.name} RH",
                    f"    road_power = t_road_l * {wl} + t_road_r * {wr}"]
        s = {k: lay.state(k) for k in CONTACT_STATES}
        R = rp("tyre_radius_m")
        return [
            f"    # {road.name}: brush-model slip; the belts J10 alone, the tyre force drives the half-masses",
            f"    vl = x[{s['vehicle_speed_lh']}]",
            f"    vr = x[{s['vehicle_speed_rh']}]",
            f"    dfz = x[{s['load_transfer']}]",
            f"    fzl = max({rp('wheel_load_lh_n')} - 0.5 * dfz, 0.0)",
            f"    fzr = max({rp('wheel_load_rh_n')} - 0.5 * dfz, 0.0)",
            f"    vrl = {wl} * {R}",
            f"    vrr = {wr} * {R}",
            f"    fxl, dul, kl = tread_contact(x[{s['tread_lh']}], vrl, vl, {rp('road_mu')} * fzl, {rp('peak_slip_lh')}, "
            f"{rp('relaxation_length_m')})",
            f"    fxr, dur, kr = tread_contact(x[{s['tread_rh']}], vrr, vr, {rp('road_mu')} * fzr, {rp('peak_slip_rh')}, "
            f"{rp('relaxation_length_m')})",
            f"    f_rdl = road_force(vl, {common})",
            f"    f_rdr = road_force(vr, {common})",
            f"    t_road_l = fxl * {R}  # the road's reaction on the belt",
            f"    t_road_r = fxr * {R}",
            "    road_power = f_rdl * vl + f_rdr * vr",
            f"    dvl = (fxl - f_rdl) * {rp('inv_half_mass_per_kg')}",
            f"    dvr = (fxr - f_rdr) * {rp('inv_half_mass_per_kg')}",
            f"    {dx}[{s['vehicle_speed_lh']}] = dvl",
            f"    {dx}[{s['vehicle_speed_rh']}] = dvr",
            f"    {dx}[{s['tread_lh']}] = dul",
            f"    {dx}[{s['tread_rh']}] = dur",
            "    # load transfer: the body pitches on its suspension (a damped mode) towards the",
            "    # quasi-static m a h / L, so the front axle unloads late in a snap-start",
            f"    dfz_rate = x[{s['load_transfer_rate']}]",
            f"    {dx}[{s['load_transfer']}] = dfz_rate",
            f"    {dx}[{s['load_transfer_rate']}] = {rp('pitch_w2')} * ({rp('transfer_kg_per')} * 0.5 * (dvl + dvr) - dfz) "
            f"- {rp('pitch_2zw')} * dfz_rate",
            f"    {dx}[{s['energy_tyre_contact_j']}] = fxl * (vrl - vl) + fxr * (vrr - vr)",
            f"    aux[{lay.aux_index('road.fx_l')}] = fxl",
            f"    aux[{lay.aux_index('road.fx_r')}] = fxr",
            f"    aux[{lay.aux_index('road.kappa_l')}] = kl",
            f"    aux[{lay.aux_index('road.kappa_r')}] = kr",
            f"    aux[{lay.aux_index('road.fz_l')}] = fzl",
            f"    aux[{lay.aux_index('road.fz_r')}] = fzr",
        ]

    def record(self) -> str:
        """One record row from the state, the first stage's derivative, torques and aux."""
        lay = self.lay
        rows = self.record_rows()
        series = lay.series_channels  # a sweep's narrower buffer: the same values, fewer columns
        if set(rows) != set(lay.channels) or len(series) >= lay.n_ch:  # the width tells the two apart
            raise RuntimeError("codegen: the record row does not match the layout's channels")
        L = [JIT, "def record(rec, row, t, x, k1, p, elem_t, aux):",
             '    """One row of every channel (layout.Layout.channels) at time t; into a buffer of',
             f'    {len(series)} columns only layout.Layout.series_channels (what a sweep reads)."""',
             f"    if rec.shape[1] == {len(series)}:"]
        L += [f"        rec[row, {j}] = {rows[name]}" for j, name in enumerate(series)]
        L += ["        return"]
        L += [f"    rec[row, {lay.channel(name)}] = {expr}" for name, expr in rows.items()]
        return "\n".join(L)

    def picked(self) -> str:
        """A record of the series channels that evaluates only the coupling torques a run
        asked for (Simulator(record_torques=...)): ``coupling_torques``, the couplings' lines
        of ``deriv`` each behind its flag, and ``record_picked``, the series row written into
        the columns ``perm`` names (the kept channels first, so a history is a view of them).
        A sweep whose outputs read one torque series skips the rest of the right-hand side at
        every record (about half of what recording cost a fast run)."""
        lay = self.lay
        L = [JIT, "def coupling_torques(x, p, elem_t, want):",
             '    """elem_t[i]: the torque of coupling i where want[i] (the same line as deriv\'s), NaN',
             '    elsewhere."""']
        L += self.coupling_inputs()
        for i, e in enumerate(self.cs):
            L += [f"    if want[{i}]:", f"        {self.coupling(e)}  # {e.name}", f"        elem_t[{i}] = t_{e.name}",
                  "    else:", f"        elem_t[{i}] = np.nan"]
        rows = self.record_rows()
        R = [JIT, "def record_picked(rec, row, t, x, p, elem_t, perm):",
             '    """The series channels (layout.Layout.series_channels) of time t, channel j into column',
             '    perm[j]: from the state and the coupling torques alone."""']
        for j, name in enumerate(lay.series_channels):
            expr = rows[name].split("  #")[0]
            if "k1[" in expr or "aux[" in expr:
                raise RuntimeError(f"codegen: series channel {name} needs the whole right-hand side ({expr})")
            R.append(f"    rec[row, perm[{j}]] = {rows[name]}")
        return "\n".join(L) + "\n\n\n" + "\n".join(R)

    def record_rows(self) -> dict[str, str]:
        """Every channel's expression (and the element's name as a comment), in record order."""
        d, lay = self.d, self.lay
        n = d.n_dof
        rows: dict[str, str] = {}  # channel -> its line's right-hand side (and the element's name)

        def put(name: str, expr: str, note: str = "") -> None:
            rows[name] = expr + (f"  # {note}" if note else "")

        put("time_s", "t")
        for i, j in enumerate(self.names):
            put(f"angle_{j}_rad", f"x[{i}]")
        for i, j in enumerate(self.names):
            put(f"speed_{j}_rad_s", f"x[{n + i}]")
        for i, j in enumerate(self.names):
            put(f"net_torque_{j}_nm", f"k1[{n + i}] / p[{lay.param('inv_j.' + j)}]")
        for i, e in enumerate(self.cs):
            put(f"torque_{e.name}_nm", f"elem_t[{i}]", e.name)
        for e in self.cs:
            defl = f"x[{e.a}]" if e.b == GROUND else f"x[{e.a}] - {_p(lay, e.name, 'ratio')} * x[{e.b}]"
            put(f"deflection_{e.name}_rad", defl, e.name)
        ax = lay.aux_index
        cl = d.clutch
        for name, a in zip(("clutch_torque_nm", "clutch_slip_rad_s", "clutch_capacity_kinetic_nm",
                            "clutch_capacity_static_nm", "clutch_stuck"), ("clutch", "slip", "capk", "caps", "stuck")):
            put(name, f"aux[{ax('clutch.' + a)}]", cl.name)
        put("clamp_load_n", f"aux[{ax('clutch.caps')}] / ({_p(lay, cl.name, 'faces_x_radius_m')} * "
                            f"{_p(lay, cl.name, 'mu_static')})", cl.name)
        for name, a in zip(("engine_torque_nm", "throttle_effective", "engine_torque_driver_nm"), ("te", "thr", "tdrv")):
            put(name, f"aux[{ax('engine.' + a)}]", d.engine.name)
        for s in lay.states[2 * n:]:
            if s.startswith("energy_") and s != "energy_tyre_contact_j":
                put(s, f"x[{lay.state(s)}]")
        road = d.road
        R = _p(lay, road.name, "tyre_radius_m")
        if road.law == "road":
            # rolling without slip: the car moves with the belts, the tyre force is the tyre torque / R
            tyres = {e.b: i for i, e in enumerate(self.cs) if e.tyre}
            put("vehicle_speed_lh_m_s", f"x[{n + road.a}] * {R}", road.name)
            put("vehicle_speed_rh_m_s", f"x[{n + road.b}] * {R}")
            put("tyre_force_lh_n", f"elem_t[{tyres[road.a]}] / {R}")
            put("tyre_force_rh_n", f"elem_t[{tyres[road.b]}] / {R}")
            put("slip_ratio_lh", "0.0")
            put("slip_ratio_rh", "0.0")
            put("wheel_load_lh_n", _p(lay, road.name, "wheel_load_lh_n"))
            put("wheel_load_rh_n", _p(lay, road.name, "wheel_load_rh_n"))
            put("energy_tyre_contact_j", "0.0")
        else:
            put("vehicle_speed_lh_m_s", f"x[{lay.state('vehicle_speed_lh')}]", road.name)
            put("vehicle_speed_rh_m_s", f"x[{lay.state('vehicle_speed_rh')}]")
            put("tyre_force_lh_n", f"aux[{ax('road.fx_l')}]")
            put("tyre_force_rh_n", f"aux[{ax('road.fx_r')}]")
            put("slip_ratio_lh", f"aux[{ax('road.kappa_l')}]")
            put("slip_ratio_rh", f"aux[{ax('road.kappa_r')}]")
            put("wheel_load_lh_n", f"aux[{ax('road.fz_l')}]")
            put("wheel_load_rh_n", f"aux[{ax('road.fz_r')}]")
            put("energy_tyre_contact_j", f"x[{lay.state('energy_tyre_contact_j')}]")
        th = d.thermal
        if th is not None:
            for name, rise, start in zip(THERMAL_CHANNELS, THERMAL_STATES, ("facing", "pressure_plate", "flywheel")):
                put(name, f"{_p(lay, th.name, start + '_initial_c')} + x[{lay.state(rise)}]", th.name)
        return rows

    def clamp_target(self) -> str:
        lay, cl = self.lay, self.d.clutch
        t = _ident(f"{cl.name}.release").lower()
        return "\n".join([
            JIT, "def clamp_target_n(pedal, p):",
            '    """The clamp load [N] the release system heads for at a pedal position (clipped to 0..1)."""',
            *self.tables(),
            f"    return {_p(lay, cl.name, 'max_clamp_load_n')} * interp(min(max(pedal, 0.0), 1.0), p, o_{t}, n_{t})"])


# -- assembling a module ------------------------------------------------------------------------
HERE = Path(__file__).resolve().parent
# the drivers, written once for any description, and the functions of theirs each module copies
TEMPLATES = {
    "rk4": ("kernel.py", ("bookkeeping", "advance")),
    "fast": ("implicit.py", (
        "MAX_NEWTON", "E_TOL", "DEFAULT_THETA", "DEFAULT_ATOL_NM", "DEFAULT_RTOL", "ST_SUBSTEPS", "ST_NEWTON",
        "ST_REJECTED", "ST_FAILED", "N_STATS", "FAIL_NEWTON", "FAIL_BUDGET", "_net_engine_side", "_slopes", "_solve_step", "_clamp_at", "H_A1", "H_A2", "H_H1",
        "H_H2", "H_VALID", "H_NEXT", "H_SLOPES", "H_SLOPE_AGE", "H_SLOPE_STUCK", "H_HOLD", "H_HOLD_OK", "N_HIST", "SLOPE_EVERY", "H_MIN_S",
        "H_HOLD_MIN_S",
        "MAX_ATTEMPTS", "MAX_TINY",
        "_predict_all", "_error_ratio", "_macro_step", "advance_fast")),
    "block": ("vector.py", ("_at", "_lookup", "_peak", "_record_b", "advance_b")),
}


def _template(kind: str) -> str:
    """The drivers' source, copied as written (read as text: the template files need not,
    and the block's Python side cannot, be imported here)."""
    filename, names = TEMPLATES[kind]
    text = (HERE / filename).read_text()
    lines = text.splitlines()
    found = {}
    for node in ast.parse(text).body:
        if isinstance(node, (ast.FunctionDef, ast.Assign)) and _defined(node) in names:
            first = min([d.lineno for d in getattr(node, "decorator_list", [])] + [node.lineno])
            found[_defined(node)] = "\n".join(lines[first - 1:node.end_lineno])
    missing = [n for n in names if n not in found]
    if missing:
        raise RuntimeError(f"codegen: {filename} has no template {', '.join(missing)}")
    return f"# ---- copied from sim_core/{filename} ----\n" + "\n\n\n".join(found[n] for n in names)


def _defined(node) -> str:
    if isinstance(node, ast.FunctionDef):
        return node.name
    return node.targets[0].id if isinstance(node.targets[0], ast.Name) else ""


HEADER = '''"""Generated by sim_core.codegen for the driveline description below: do not edit (the
file is rewritten under a new name when the description or the laws change).

{summary}
"""
import numpy as np
from numba import njit  # noqa: F401

from sim_core.laws import *  # noqa: F401,F403  (the element laws)
from sim_core.layout import N_U, N_Z, U_PEDAL, U_THROTTLE, Z_BREAKAWAY, Z_CLAMP, Z_DIVERGED, Z_LOCK_T, Z_NREC, Z_STUCK  # noqa: F401

SOURCES_HASH = "{sources}"  # of the kernel sources this file was generated with
'''


def summary(desc: Description) -> str:
    lines = [f"inertias ({desc.n_dof}): " + ", ".join(desc.inertia_names), "elements:"]
    for e in desc.elements:
        a = "ground" if e.a == GROUND else desc.inertia_names[e.a]
        b = "ground" if e.b == GROUND else desc.inertia_names[e.b]
        lines.append(f"  {e.name:<16} {e.law:<10} {a}-{b}" + ("  geared" if e.geared else "") + f"  {e.description}")
    return "\n".join(lines)


def _constants_text(c: dict[str, object]) -> str:
    return "\n".join(f"{k} = {v!r}" for k, v in c.items())


def scalar_source(desc: Description) -> str:
    """The scalar kernels of a description: RK4 (:mod:`kernel`) and the fast integrator
    (:mod:`implicit`), which records with the same right-hand side."""
    lay = layout_of(desc)
    g = Scalar(desc, lay)
    parts = [HEADER.format(summary=summary(desc), sources=SOURCES_HASH), _constants_text(constants(desc, lay)),
             g.clamp_target(), g.deriv(), g.record(), _template("rk4")]
    if fast_refusal(desc) is None and TEMPLATES["fast"][1]:
        parts += [g.picked(), implicit_source(desc, lay), _template("fast")]
    return "\n\n\n".join(parts) + "\n"


def fast_refusal(desc: Description) -> str | None:
    """Why the fast integrator cannot run a description (None: it can). RK4 and the
    lock-step batch run it all the same; the simulator refuses ``integrator="fast"``."""
    if desc.road.law != "road":
        return "the fast integrator has no tyre-road slip model"
    try:
        tree(desc)
    except UnsupportedDescription as exc:
        return str(exc)
    return None


def tree(desc: Description) -> tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...], int]:
    """The fast integrator's elimination order: (ORDER, PARENT, VIA, ROOT), each inertia of
    the free driveline (all but the engine's) with its parent and the coupling between
    them, leaves first. The root is the inertia where most couplings meet (the
    differential: the chain from the plate and both wheel branches)."""
    engine_side = desc.clutch.a  # its speed is the engine's: integrated on its own, not in the tree
    on_engine = [e.name for e in desc.couplings if engine_side in (e.a, e.b)]
    if on_engine:
        raise UnsupportedDescription(f"the fast integrator takes no coupling on the engine's inertia "
                                     f"{desc.inertia_names[engine_side]} (here: {', '.join(on_engine)})")
    cs = [(i, e) for i, e in enumerate(desc.couplings) if e.b != GROUND]
    adj: dict[int, list[tuple[int, int]]] = {}
    for i, e in cs:
        adj.setdefault(e.a, []).append((e.b, i))
        adj.setdefault(e.b, []).append((e.a, i))
    degree = {j: len(v) for j, v in adj.items()}
    root = max(sorted(degree), key=lambda j: (degree[j], j))
    order, parent, via = [], [], []
    seen = {root}
    stack = [(root, -1, -1)]
    visit = []
    while stack:  # depth-first from the root, then reversed: children before parents
        node, par, e = stack.pop()
        visit.append((node, par, e))
        for nb, ee in adj[node]:
            if nb not in seen:
                seen.add(nb)
                stack.append((nb, node, ee))
    for node, par, e in reversed(visit):
        if par >= 0:
            order.append(node)
            parent.append(par)
            via.append(e)
    free = set(range(desc.n_dof)) - {desc.clutch.a}
    if set(order) | {root} != free or len(cs) != len(order):
        raise UnsupportedDescription("the fast integrator needs the driveline from the clutch plate on to be one "
                                     "tree of couplings (no loops, nothing loose)")
    return tuple(order), tuple(parent), tuple(via), root


class Implicit(Scalar):
    """Emits the fast integrator's per-coupling Newton terms."""

    def law_args(self, e: Element) -> str:
        law = e.coupling_law
        args = ", ".join(_p(self.lay, e.name, k) for k in law.params)
        if law.table:
            t = _ident(f"{e.name}.table").lower()
            args += f", p, o_{t}, n_{t}, {_p(self.lay, e.name, 'stop_stiffness_nm_per_rad')}"
        return args

    def ratio(self, e: Element) -> list[str]:
        return [f"    r_{e.name} = {_p(self.lay, e.name, 'ratio')}"] if e.geared else []

    def nu1(self, e: Element) -> str:
        if e.b == GROUND:
            return f"v1[{e.a}]"
        return f"v1[{e.a}] - r_{e.name} * v1[{e.b}]" if e.geared else f"v1[{e.a}] - v1[{e.b}]"

    def own(self) -> dict[str, int]:
        return {e.name: i for i, e in enumerate([e for e in self.cs if e.own_loss])}

    # -- runs of couplings in one loop ---------------------------------------------------------
    # A Newton pass unrolled per coupling is ~1 KB of machine code per coupling: on the x86 of
    # this project's machines its ~12 KB per pass ran from the instruction decoders, not the
    # micro-op cache (perf: samples spread evenly over it, where the hand-written loop of cbe128d
    # spent two thirds of its time in 3 KB). So consecutive couplings of one law (the ten lash
    # zones of the reference vehicle) run in one loop over constant index tables, as the
    # hand-written kernel did; the operations and their order are the same as unrolled.
    def runs(self) -> list[list[int]]:
        """The couplings in element order, as runs: a run of several is taken in one loop
        (same law, no table, not to ground, sharing the damper loss, parameters at a constant
        stride); any other coupling is a run of one, written out."""
        out: list[list[int]] = []
        for i, e in enumerate(self.cs):
            if out and len(out[-1]) and self._loopable(e):
                j = out[-1][-1]
                f = self.cs[j]
                if self._loopable(f) and f.law == e.law and j == i - 1 and self._stride(out[-1] + [i]) is not None:
                    out[-1].append(i)
                    continue
            out.append([i])
        return out

    def _loopable(self, e: Element) -> bool:
        return not e.coupling_law.table and e.b != GROUND and not e.own_loss

    def _stride(self, members: list[int]) -> int | None:
        """The parameter block stride of a run (each member's block at a constant distance, the
        law's numbers at the same offsets in it), or None."""
        def offs(i):
            e = self.cs[i]
            r = self.lay.param(f"{e.name}.ratio")
            return r, tuple(self.lay.param(f"{e.name}.{k}") - r for k in e.coupling_law.params)
        first, rel = offs(members[0])
        if len(members) == 1:
            return 0
        stride = offs(members[1])[0] - first
        for k, i in enumerate(members):
            r, o = offs(i)
            if o != rel or r != first + k * stride:
                return None
        return stride

    def run_tables(self) -> list[str]:
        """The constant index tables of the loops (module level)."""
        L = []
        for g, m in enumerate(self.runs()):
            if len(m) < 2:
                continue
            es = [self.cs[i] for i in m]
            L += [f"RUN{g}_A = np.array({[e.a for e in es]!r}, dtype=np.int64)  # {', '.join(e.name for e in es)}",
                  f"RUN{g}_B = np.array({[e.b for e in es]!r}, dtype=np.int64)",
                  f"RUN{g}_GEARED = np.array({[e.geared for e in es]!r})"]
        return L

    def run_head(self, g: int, m: list[int]) -> tuple[list[str], dict[str, str]]:
        """The loop head of run g and the index expressions of its members (the loop's e, a, b, r),
        or for a run of one the literal ones."""
        if len(m) == 1:
            i = m[0]
            e = self.cs[i]
            x = {"E": str(i), "A": str(e.a), "B": "" if e.b == GROUND else str(e.b),
                 "r": f"r_{e.name}" if e.geared else "", "args": self.law_args(e), "pre": f"pre[{i}]",
                 "name": e.name, "note": f"{e.name}: {e.description}", "ind": "    "}
            return self.ratio(e), x
        es = [self.cs[i] for i in m]
        law = es[0].coupling_law
        r0 = self.lay.param(f"{es[0].name}.ratio")
        stride = self._stride(m)
        args = ", ".join(f"p[q + {self.lay.param(f'{es[0].name}.{k}') - r0}]" for k in law.params)
        head = [f"    for k in range({len(m)}):  # {', '.join(e.name for e in es)}: {law.name}",
                f"        e = {m[0]} + k",
                f"        a = RUN{g}_A[k]",
                f"        b = RUN{g}_B[k]",
                f"        q = {r0} + {stride} * k",
                f"        r = p[q] if RUN{g}_GEARED[k] else 1.0"]
        x = {"E": "e", "A": "a", "B": "b", "r": "r", "args": args,  # (a run has no own-loss coupling: no name)
             "pre": f"{INLINE_PREFIX}{law.start}(d0[e], {args})", "name": "", "note": law.name, "ind": "        "}
        return head, x

    @staticmethod
    def rel_speed(x: dict[str, str]) -> str:
        if not x["B"]:
            return f"v1[{x['A']}]"
        return f"v1[{x['A']}] - {x['r']} * v1[{x['B']}]" if x["r"] else f"v1[{x['A']}] - v1[{x['B']}]"

    def newton(self, order, parent, via, root) -> list[str]:
        """One Newton pass: ``newton_residual`` (every force at the end speeds v1: the residual R,
        the diagonal D of the linear system, one off-diagonal O per coupling, into the Newton work
        array ``nw``) and ``newton_update`` (the tree elimination in local variables, leaves first,
        then back-substitution from the root; the update into ``nw`` too). The operations and
        their order are those of the hand-written loop over arrays, so results are bit for bit
        the same."""
        d, own = self.d, self.own()
        n = d.n_dof
        eng, pl, bl, br = d.clutch.a, d.clutch.b, d.road.a, d.road.b
        R, D, O = "NW_R + ", "NW_D + ", "NW_O + "
        L = ["", "", JIT_INLINE,
             "def newton_residual(x, v1, d0, nu0, pre, h, theta, p, mh, stuck, t_eng, t_cl, t_rdl, t_rdr, own_work, nw):",
             '    """(residual work over the step, damper work of the couplings sharing one loss, every coupling',
             '    still on one linear piece) at the end speeds v1, the system into nw; J1 merged into J2 when stuck."""',
             *self.tables(),
             "    for i in range(N_DOF):  # residual: forces - M (v1 - v0) / h",
             "        nw[NW_D + i] = mh[i]",
             "        nw[NW_R + i] = -(v1[i] - x[N_DOF + i]) * mh[i]",
             f"    nw[{R}{eng}] += t_eng - t_cl", f"    nw[{R}{pl}] += t_cl", f"    nw[{R}{bl}] -= t_rdl",
             f"    nw[{R}{br}] -= t_rdr", "    damp_work = 0.0", "    linear = True"]
        for g, m in enumerate(self.runs()):
            head, x = self.run_head(g, m)
            t = x["ind"]
            E, A, B, r = x["E"], x["A"], x["B"], x["r"]
            L += head
            if len(m) == 1:
                L.append(f"    # {x['note']}")
            L += [f"{t}nu1 = {self.rel_speed(x)}",
                  f"{t}d1 = d0[{E}] + 0.5 * h * (nu0[{E}] + nu1)",
                  f"{t}fel, kel, c, lin = {INLINE_PREFIX}{self.cs[m[0]].coupling_law.force}(d0[{E}], d1, {x['pre']}, {x['args']})",
                  f"{t}fd = c * (theta * nu1 + (1.0 - theta) * nu0[{E}])",
                  (f"{t}own_work[{own[x['name']]}] = fd * 0.5 * (nu0[{E}] + nu1)" if x["name"] in own else
                   f"{t}damp_work += fd * 0.5 * (nu0[{E}] + nu1)"),
                  f"{t}fe = fel + fd",
                  f"{t}kap = kel * 0.5 * h + c * theta",
                  f"{t}nw[{R}{A}] -= fe",
                  f"{t}nw[{D}{A}] += kap"]
            if B:
                L += [f"{t}nw[{R}{B}] += " + (f"{r} * fe" if r else "fe"),
                      f"{t}nw[{D}{B}] += kap" + (f" * {r} * {r}" if r else ""),
                      f"{t}nw[{O}{E}] = -kap" + (f" * {r}" if r else "")]
            else:
                L.append(f"{t}nw[{O}{E}] = 0.0")
            L.append(f"{t}linear = linear and lin")
        L += ["    if stuck:  # J1 and J2 as one body: the engine's equation merged into the plate's",
              f"        nw[{D}{pl}] += nw[{D}{eng}]", f"        nw[{R}{pl}] += nw[{R}{eng}]", f"        nw[{R}{eng}] = 0.0",
              "    # the work the residual torques would do over the step, at the mean speed and at the",
              "    # speed change they would cause (so also at rest)",
              "    work = 0.0",
              "    for i in range(N_DOF):",
              "        work += abs(nw[NW_R + i]) * (0.5 * abs(x[N_DOF + i] + v1[i]) + abs(nw[NW_R + i]) / mh[i])",
              "    work *= h", "    return work, damp_work, linear"]
        # the update
        nc = len(self.cs)
        L += ["", "", JIT_INLINE, "def newton_update(nw, stuck, slope_e, slope_l, slope_r, v1):",
              '    """One Newton update of the end speeds v1 from newton_residual\'s system, the slopes of the',
              '    engine side and the road loads on the diagonal; the update into nw[NW_DELTA:]."""']
        L += [f"    R{i} = nw[{R}{i}]" for i in range(n)]
        L += [f"    D{i} = nw[{D}{i}]" for i in range(n)]
        L += [f"    O{e} = nw[{O}{e}]" for e in range(nc)]
        L += ["    if stuck:", f"        D{pl} -= 0.5 * slope_e", "    else:", f"        D{eng} -= 0.5 * slope_e",
              f"    D{bl} += 0.5 * slope_l", f"    D{br} += 0.5 * slope_r",
              "    # tree elimination, leaves first (each diagonal kept inverted for the back-substitution)"]
        names = d.inertia_names
        for i, q, e in zip(order, parent, via):
            L += [f"    D{i} = 1.0 / D{i}  # {names[i]}, into {names[q]} by {self.cs[e].name}",
                  f"    g = O{e} * D{i}", f"    D{q} -= g * O{e}", f"    R{q} -= g * R{i}"]
        L.append(f"    U{root} = R{root} / D{root}  # {names[root]}, the root")
        for i, q, e in reversed(list(zip(order, parent, via))):
            L.append(f"    U{i} = (R{i} - O{e} * U{q}) * D{i}")
        L += [f"    U{eng} = U{pl} if stuck else R{eng} / D{eng}"]
        for i in range(n):
            L += [f"    nw[NW_DELTA + {i}] = U{i}", f"    v1[{i}] += U{i}"]
        return L

    def source(self) -> str:
        d, lay = self.d, self.lay
        order, parent, via, root = tree(d)
        tables = self.tables()
        own = self.own()
        n = d.n_dof
        # the Newton work array: the update, the residual, the diagonal, one off-diagonal per coupling
        L = [f"N_OWN = {len(own)}", f"NW_DELTA = 0", f"NW_R = {n}", f"NW_D = {2 * n}", f"NW_O = {3 * n}",
             f"N_NW = {3 * n + len(self.cs)}", *self.run_tables(), ""]
        # the coupling laws' Newton functions, inlined by numba into the unrolled couplings_*:
        # LLVM alone leaves one call per coupling (each law too big to inline at 11 call sites)
        used = sorted({getattr(e.coupling_law, k) for e in self.cs for k in ("start", "force", "linear")})
        L += [f"{INLINE_PREFIX}{f} = njit(inline=\"always\", error_model=\"numpy\", _nrt=False)({f}.py_func)" for f in used]
        L.append("")
        # the special elements' laws at the packed parameters
        eng, cl, road = d.engine, d.clutch, d.road
        tab = _ident(f"{eng.name}.full_load").lower()
        ep = ", ".join(_p(lay, eng.name, k) for k in (
            "friction_nm", "friction_nm_per_rad_s", "governor_gain_per_rad_s", "governor_rad_s",
            "idle_gain_per_rad_s", "idle_rad_s", "idle_feedforward"))
        rp = lambda k: _p(lay, road.name, k)  # noqa: E731
        L += [JIT_INLINE, "def engine_at(w, throttle, gi, p):", *tables,
              f"    return engine(w, throttle, gi, interp(w, p, o_{tab}, n_{tab}), {ep})  # {eng.name}", "", "",
              JIT_INLINE, "def governor_demand_at(w, gi, p):",
              f"    return governor_demand(w, gi, {_p(lay, eng.name, 'governor_gain_per_rad_s')}, "
              f"{_p(lay, eng.name, 'governor_rad_s')})", "", "",
              JIT_INLINE, "def governor_integrates_at(w, gi, throttle, u_gov, p):",
              f"    return governor_integrates(w, gi, throttle, u_gov, {_p(lay, eng.name, 'governor_rad_s')})", "", "",
              JIT_INLINE, "def kinetic_mu_at(slip, p, x):", *(tables if d.thermal is not None else []),
              *self.thermal_mu("x", "slip"),
              f"    return kinetic_mu(slip, {self.mu_kinetic()}, "
              f"{_p(lay, cl.name, 'mu_kinetic_gradient_s_per_m')}, {_p(lay, cl.name, 'effective_radius_m')})", "", "",
              JIT_INLINE, "def road_at(w, p):",
              f"    return road_torque(w, {rp('tyre_radius_m')}, {rp('headwind_m_s')}, {rp('rolling_n')}, "
              f"{rp('standstill_m_s')}, {rp('aero_n_per_m2_s2')}, {rp('grade_n')})  # {road.name}", "", ""]
        # each coupling's deflection and rate at the start of a step
        L += [JIT_INLINE, "def couplings_state(x, p, d0, nu0):"]
        for i, e in enumerate(self.cs):
            L += self.ratio(e)
            n = d.n_dof
            if e.b == GROUND:
                L += [f"    d0[{i}] = x[{e.a}]  # {e.name}", f"    nu0[{i}] = x[{n + e.a}]"]
            elif e.geared:
                L += [f"    d0[{i}] = x[{e.a}] - r_{e.name} * x[{e.b}]  # {e.name}",
                      f"    nu0[{i}] = x[{n + e.a}] - r_{e.name} * x[{n + e.b}]"]
            else:
                L += [f"    d0[{i}] = x[{e.a}] - x[{e.b}]  # {e.name}", f"    nu0[{i}] = x[{n + e.a}] - x[{n + e.b}]"]
        L += ["", "", JIT_INLINE, "def couplings_start(d0, p):", '    """What each coupling law keeps from the start of a step."""',
              *tables]
        L.append("    return (" + " ".join(f"{INLINE_PREFIX}{e.coupling_law.start}(d0[{i}], {self.law_args(e)}),"
                                       for i, e in enumerate(self.cs)) + ")")
        L += self.newton(order, parent, via, root)
        # the one-pass linear update: end torques and damper work if every coupling stays on its piece
        L += ["", "", JIT_INLINE, "def couplings_linear(v1, d0, nu0, pre, h, theta, p, elem_t, own_lin):",
              '    """(every coupling still on its start piece at v1, the damper work); the end torques into elem_t."""',
              *tables, "    damp_work = 0.0"]
        for g, m in enumerate(self.runs()):
            head, x = self.run_head(g, m)
            t, E = x["ind"], x["E"]
            L += head
            L += [f"{t}nu1 = {self.rel_speed(x)}" + ("  # " + x["name"] if x["name"] else ""),
                  f"{t}d1 = d0[{E}] + 0.5 * h * (nu0[{E}] + nu1)",
                  f"{t}lin, te, c = {INLINE_PREFIX}{self.cs[m[0]].coupling_law.linear}(d0[{E}], d1, nu1, {x['pre']}, {x['args']})",
                  f"{t}elem_t[{E}] = te",
                  f"{t}if not lin:  # off its piece: the update is not taken (elem_t, own_lin unused)",
                  f"{t}    return False, 0.0",
                  (f"{t}own_lin[{own[x['name']]}] = " if x["name"] in own else f"{t}damp_work += ")
                  + f"c * (theta * nu1 + (1.0 - theta) * nu0[{E}]) * 0.5 * (nu0[{E}] + nu1)"]
        L.append("    return True, damp_work")
        # the end torques by the coupling laws (the RK4 kernel's definition)
        L += ["", "", JIT, "def couplings_end(v1, d0, nu0, h, p, elem_t):", *tables]  # once per step at most: a call, less to compile
        for i, e in enumerate(self.cs):
            L += self.ratio(e)
            law = e.coupling_law
            L += [f"    nu1 = {self.nu1(e)}  # {e.name}", f"    d1 = d0[{i}] + 0.5 * h * (nu0[{i}] + nu1)"]
            args = ", ".join(_p(lay, e.name, k) for k in law.params)
            if law.table:
                t = _ident(f"{e.name}.table").lower()
                spring = f"table_spring(d1, p, o_{t}, n_{t}, {_p(lay, e.name, 'stop_stiffness_nm_per_rad')})"
                L.append(f"    elem_t[{i}] = {law.torque}(nu1, {spring}, {args})[0]")
            else:
                L.append(f"    elem_t[{i}] = {law.torque}(d1, nu1, {args})[0]")
        L += ["", "", JIT_INLINE, "def book_losses(x, xn, h, damp_work, own_work, p):",
              '    """The step\'s damper losses into their energy states (and the clutch\'s slip heat into its'
              ' thermal network)."""', *(tables if d.thermal is not None else [])]
        if SHARED_LOSS in lay.states:
            k = lay.state(SHARED_LOSS)
            L.append(f"    xn[{k}] = x[{k}] + h * damp_work")
        for name, j in own.items():
            k = lay.state(f"energy_{name}_j")
            L.append(f"    xn[{k}] = x[{k}] + h * own_work[{j}]  # {name}")
        th = d.thermal
        if th is not None:  # the thermal network, explicit (its time constants are seconds), heated by the step's slip heat
            sx = [lay.state(k) for k in THERMAL_STATES]
            L += [f"    power = (xn[{lay.state('energy_clutch_slip_j')}] - x[{lay.state('energy_clutch_slip_j')}]) / h",
                  f"    dtf, dtp, dtw, q_amb = thermal_rates({self.thermal_args('x', 'power')})  # {th.name}",
                  f"    xn[{sx[0]}] = x[{sx[0]}] + h * dtf", f"    xn[{sx[1]}] = x[{sx[1]}] + h * dtp",
                  f"    xn[{sx[2]}] = x[{sx[2]}] + h * dtw", f"    xn[{sx[3]}] = x[{sx[3]}] + h * q_amb"]
        L.append("    return")
        return "\n".join(L)


def implicit_source(desc: Description, lay: Layout) -> str:
    return Implicit(desc, lay).source()


# -- the lock-step block (vector.py): NV variants per compiled call ---------------------------------
NV = 16  # variants per block: 2 AVX-512 / 4 AVX2 registers of float64 per quantity
STAGES = ("first", "mid", "last")
# the table look-ups in fixed slots of m points (their cost grows with m; the reference
# vehicle: 5 and 13 points): a coupling's table, the engine's full-load curve
MAX_TABLE_POINTS = 8
MAX_FL_POINTS = 16


class Block(Scalar):
    """Emits the lock-step block's stages: the right-hand side of every element, once per
    variant inside one loop over the variants, on the block's rows (each quantity a row of
    NV values at a constant offset, vector.py's docstring says why)."""

    def __init__(self, desc: Description, lay: Layout) -> None:
        super().__init__(desc, lay)
        if desc.road.law != "road":
            raise UnsupportedDescription("the lock-step batch has no tyre-road slip model")
        if desc.thermal is not None:
            raise UnsupportedDescription("the lock-step batch has no thermal clutch")
        n = lay.n_x
        r: dict[str, int] = {}
        r["R_X"] = 0  # the state
        r["R_DX"] = r["R_X"] + n  # the latest stage's derivative
        r["R_ACC"] = r["R_DX"] + n  # k1 + 2 k2 + 2 k3 (+ k4)
        r["R_ET"] = r["R_ACC"] + n  # coupling torques of the step's first stage (for the record)
        r["R_AUX"] = r["R_ET"] + lay.n_couplings  # its aux outputs
        # the look-ups: the engine's full-load torque and each table coupling's spring torque
        self.lookups = [(f"{desc.engine.name}.full_load", MAX_FL_POINTS)]
        self.lookups += [(f"{e.name}.table", MAX_TABLE_POINTS) for e in self.cs if e.coupling_law.table]
        r["R_S"] = r["R_AUX"] + len(lay.aux)  # scratch: one row per look-up
        r["R_Z"] = r["R_S"] + len(self.lookups)  # discrete state (layout.Z_*)
        r["R_PK"] = r["R_Z"] + 6  # peaks: four groups of N_PEAK_ROWS rows (max, t_max, min, t_min)
        r["R_F"] = r["R_PK"] + 4 * len(lay.peak_rows)  # clamp load of the step [N]
        r["R_THR"] = r["R_F"] + 1  # throttle, clipped
        r["R_TARGET"] = r["R_THR"] + 1  # clamp-load target [N]
        r["R_DF"] = r["R_TARGET"] + 1  # clamp-load change per step [N]
        r["R_DIV"] = r["R_DF"] + 1  # step at which the variant diverged (-1 = fine)
        row = r["R_DIV"] + 1
        self.slots = {}  # each table in a slot of m points: m xs (padded with +inf), m ys, its last point
        for t, m in self.lookups:
            self.slots[t] = (row, m)
            row += 2 * m + 2
        r["R_P"] = row  # the packed parameter vector up to its tables, one row each
        r["N_ROWS"] = row + lay.p_tables
        r["BLOCK_SIZE"] = r["N_ROWS"] * NV
        self.rows = r

    def at(self, row: int) -> str:
        return f"W[{row * NV} + v]"

    def prm(self, k: int) -> str:
        return self.at(self.rows["R_P"] + k)

    def P(self, element: str, value: str) -> str:
        return self.prm(self.lay.param(f"{element}.{value}"))

    def xt(self, i: int, kind: str) -> str:
        r = self.rows
        if kind == "first":
            return self.at(r["R_X"] + i)
        return f"{self.at(r['R_X'] + i)} + a * {self.at(r['R_DX'] + i)}"

    def put(self, i: int, expr: str, kind: str) -> list[str]:
        r = self.rows
        x, dx, acc = self.at(r["R_X"] + i), self.at(r["R_DX"] + i), self.at(r["R_ACC"] + i)
        if kind == "first":
            return [f"        d = {expr}", f"        {dx} = d", f"        {acc} = d"]
        if kind == "mid":
            return [f"        d = {expr}", f"        {dx} = d", f"        {acc} = {acc} + 2.0 * d"]
        return [f"        new = {x} + sixth * ({acc} + ({expr}))", f"        {x} = new",
                "        bad += 0 if new - new == 0.0 else 1  # inf - inf and NaN - NaN are NaN"]

    def stage(self, kind: str) -> str:
        d, lay, r = self.d, self.lay, self.rows
        n = d.n_dof
        args = {"first": "W, t", "mid": "W, a", "last": "W, a, sixth"}[kind]
        L = [JIT, f"def stage_{kind}({args}):",
             f'    """One RK4 stage ({kind}) for every variant of the block (vector.py: advance_b)."""',
             "    _wide_vectors()", "    bad = 0",
             "    # the table look-ups first, each in a loop of its own (inside the long loop below they",
             "    # leave too few registers: measured 20 % slower)"]
        eng = d.engine
        for k, (t, m) in enumerate(self.lookups):
            row, _ = self.slots[t]
            L.append("    for v in range(NV):")
            if t.startswith(eng.name + "."):
                L.append(f"        {self.at(r['R_S'] + k)} = _lookup(W, v, {self.xt(n + eng.b, kind)}, {row}, {m})"
                         f"  # {eng.name}: full-load torque")
                continue
            e = d.element(t.split(".")[0])
            da = self.xt(e.a, kind)
            dd = da if e.b == GROUND else (f"({da}) - ({self.xt(e.b, kind)})" if not e.geared else
                                           f"({da}) - {self.P(e.name, 'ratio')} * ({self.xt(e.b, kind)})")
            L += [f"        d = {dd}  # {e.name}: its table, and its stops beyond",
                  f"        kst = {self.P(e.name, 'stop_stiffness_nm_per_rad')}",
                  f"        xs_hi = {self.at(row + 2 * m)}",
                  f"        xs_lo = {self.at(row)}",
                  f"        above = {self.at(row + 2 * m + 1)} + kst * (d - xs_hi)",
                  f"        below = {self.at(row + m)} + kst * (d - xs_lo)",
                  f"        inside = _lookup(W, v, d, {row}, {m})",
                  f"        {self.at(r['R_S'] + k)} = above if d >= xs_hi else (below if d <= xs_lo else inside)"]
        L.append("    for v in range(NV):")
        L += [f"        f{i} = {self.xt(i, kind)}  # {j.name}" for i, j in enumerate(d.inertias)]
        L += [f"        w{i} = {self.xt(n + i, kind)}" for i in range(n)]
        gov = lay.state("governor")
        L.append(f"        gi = {self.xt(gov, kind)}")
        for e in self.cs:
            if e.geared:
                L.append(f"        r_{e.name} = {self.P(e.name, 'ratio')}")
        look = {t: k for k, (t, _) in enumerate(self.lookups)}
        for e in self.cs:
            law = e.coupling_law
            pargs = ", ".join(self.P(e.name, k) for k in law.params)
            dd, dv = self.rel(e, self.f), self.rel(e, self.w)
            if law.table:
                spring = self.at(r["R_S"] + look[f"{e.name}.table"])
                L.append(f"        t_{e.name}, q_{e.name} = {law.torque}({dv}, {spring}, {pargs})  # {e.name}")
            else:
                L.append(f"        t_{e.name}, q_{e.name} = {law.torque}({dd}, {dv}, {pargs})  # {e.name}")
        ep = ", ".join(self.P(eng.name, k) for k in (
            "friction_nm", "friction_nm_per_rad_s", "governor_gain_per_rad_s", "governor_rad_s",
            "idle_gain_per_rad_s", "idle_rad_s", "idle_feedforward"))
        thr = self.at(r["R_THR"])
        L.append(f"        t_{eng.name}, u_{eng.name}, ug_{eng.name}, td_{eng.name} = engine(w{eng.b}, {thr}, gi, "
                 f"{self.at(r['R_S'] + look[eng.name + '.full_load'])}, {ep})  # {eng.name}")
        cl = d.clutch
        zc = self.at(r["R_Z"] + 0)
        if kind == "first":  # the release system: rate-limited clamp load, held through the stages
            L += [f"        fn = {zc}", f"        dF = {self.at(r['R_DF'])}",
                  f"        fn += min(max({self.at(r['R_TARGET'])} - fn, -dF), dF)",
                  f"        {zc} = fn", f"        {self.at(r['R_F'])} = fn"]
        else:
            L.append(f"        fn = {self.at(r['R_F'])}")
        terms = self.terms()
        fa = self.total([t for t in terms[cl.a] if t != f"-t_{cl.name}"])
        fb = self.total([t for t in terms[cl.b] if t != f"+t_{cl.name}"])
        cp = ", ".join(self.P(cl.name, k) for k in (
            "faces_x_radius_m", "mu_static", "mu_kinetic", "mu_kinetic_gradient_s_per_m", "effective_radius_m",
            "stick_window_rad_s", "inertia_a_kg_m2", "inertia_b_kg_m2", "slip_law"))
        L += [f"        sl_{cl.name} = w{cl.a} - w{cl.b}",
              f"        t_{cl.name}, st_{cl.name}, ck_{cl.name}, cs_{cl.name} = clutch(sl_{cl.name}, fn, {fa}, {fb}, "
              f"{cp}, td_{eng.name})  # {cl.name}"]
        road = d.road
        rp = lambda k: self.P(road.name, k)  # noqa: E731
        common = f"{rp('headwind_m_s')}, {rp('rolling_n')}, {rp('standstill_m_s')}, {rp('aero_n_per_m2_s2')}, {rp('grade_n')}"
        L += [f"        t_road_l = road_torque(w{road.a}, {rp('tyre_radius_m')}, {common})  # {road.name}",
              f"        t_road_r = road_torque(w{road.b}, {rp('tyre_radius_m')}, {common})"]
        # equations of motion, the element states
        for i in range(n):
            L += self.put(i, f"w{i}", kind)
        for i, ts in enumerate(terms):
            L += self.put(n + i, f"({self.total(ts)}) * {self.prm(lay.param('inv_j.' + self.names[i]))}", kind)
        L += self.put(gov, f"governor_rate(w{eng.b}, gi, {thr}, ug_{eng.name}, {self.P(eng.name, 'governor_rad_s')}, "
                           f"{self.P(eng.name, 'governor_integral_gain_per_rad')})", kind)
        L += self.put(lay.state("energy_engine_j"), f"t_{eng.name} * w{eng.b}", kind)
        L += self.put(lay.state("energy_clutch_slip_j"), f"t_{cl.name} * sl_{cl.name}", kind)
        shared = [f"q_{e.name}" for e in self.cs if not e.own_loss]
        if shared:
            L += self.put(lay.state(SHARED_LOSS), " + ".join(shared), kind)
        for e in self.cs:
            if e.own_loss:
                L += self.put(lay.state(f"energy_{e.name}_j"), f"q_{e.name}", kind)
        L += self.put(lay.state("energy_road_j"), f"t_road_l * w{road.a} + t_road_r * w{road.b}", kind)
        if kind == "first":  # the torques and aux for the record, the bookkeeping
            L += [f"        {self.at(r['R_ET'] + i)} = t_{e.name}" for i, e in enumerate(self.cs)]
            aux = {"clutch.clutch": f"t_{cl.name}", "clutch.slip": f"sl_{cl.name}", "clutch.capk": f"ck_{cl.name}",
                   "clutch.caps": f"cs_{cl.name}", "clutch.stuck": f"st_{cl.name}", "engine.te": f"t_{eng.name}",
                   "engine.thr": f"u_{eng.name}", "engine.tdrv": f"td_{eng.name}"}
            L += [f"        {self.at(r['R_AUX'] + lay.aux_index(k))} = {v}" for k, v in aux.items()]
            L += [f"        _peak(W, v, {i}, t_{e.name}, t)" for i, e in enumerate(self.cs)]
            L.append(f"        _peak(W, v, {len(self.cs)}, t_{cl.name}, t)")
            z = lambda k: self.at(r["R_Z"] + k)  # noqa: E731
            L += [f"        was = {z(1)}",
                  f"        locks = st_{cl.name} > 0.5 and was < 0.5",
                  f"        breaks = st_{cl.name} < 0.5 and was > 0.5",
                  f"        {z(2)} = t if locks else {z(2)}",
                  f"        {z(3)} += 1.0 if breaks else 0.0",
                  f"        {z(1)} = st_{cl.name}"]
        L.append("    return bad")
        return "\n".join(L)

    def source(self) -> str:
        lay = self.lay
        c = constants(self.d, lay)
        c.update(self.rows)
        c["NV"] = NV
        c["SLOTS"] = dict(self.slots)
        parts = [HEADER.format(summary=summary(self.d), sources=SOURCES_HASH)
                 + "from sim_core.vector import _wide_vectors\n", _constants_text(c), self.record()]
        parts += [self.stage(k) for k in STAGES]
        parts.append(_template("block"))
        return "\n\n\n".join(parts) + "\n"


def block_kernels(desc: Description) -> ModuleType:
    """The compiled lock-step block of a description's topology."""
    key = ("block", desc.key())
    if key not in _SOURCES:
        _SOURCES[key] = Block(desc, layout_of(desc)).source()
    return load("block", _SOURCES[key])


_MODULES: dict[str, ModuleType] = {}


def load(kind: str, source: str) -> ModuleType:
    """The module of a generated source, from the kernel cache (written there if new)."""
    digest = hashlib.sha1(source.encode()).hexdigest()[:12]
    name = f"sim_core_gen_{kind}_{digest}"
    mod = _MODULES.get(name)
    if mod is not None:
        return mod
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.py"
    if not path.exists() or path.read_text() != source:
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")  # atomic: parallel workers write the same file
        with os.fdopen(fd, "w") as fh:
            fh.write(source)
        os.replace(tmp, path)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # before exec: numba's cache finds the module by its name
    spec.loader.exec_module(mod)
    _MODULES[name] = mod
    return mod


_SOURCES: dict[tuple, str] = {}


def scalar_kernels(desc: Description) -> ModuleType:
    """The compiled RK4 and fast kernels of a description's topology."""
    key = ("scalar", desc.key())
    if key not in _SOURCES:
        _SOURCES[key] = scalar_source(desc)
    return load("scalar", _SOURCES[key])


def generated_path(mod: ModuleType) -> Path:
    return Path(mod.__file__)
