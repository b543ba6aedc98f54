"""The compiled hot loop: right-hand side of the driveline equations and fixed-step RK4.

Everything here is numba-compiled once (``cache=True``) and allocation-free inside the
step loop. The Python side (``simulator.py``) calls :func:`advance` once per chunk of
many 10 us steps, never once per step.

State vector ``x`` (all SI units):
    x[0:13]   angles phi_i [rad]          x[13:26] speeds omega_i [rad/s]
    x[26]     speed-governor integral [throttle fraction]
    x[27:31]  energy accumulators [J]: engine work, clutch slip loss,
              damper dissipation, road-load work
    x[31:38]  tyre-road contact (held at their initial values when slip is off):
              vehicle speed LH/RH half-masses [m/s], tread deflection LH/RH [m],
              load transferred off the driven axle [N] and its rate [N/s],
              contact-patch work [J]
Discrete state ``z`` (updated once per step, held through the RK4 stages):
    clamp load, stick flag, lock-up bookkeeping, record count, divergence flag.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from . import jitcache  # noqa: F401  (before any @njit(cache=True): content-keyed kernel cache)
from .layout import ELEMENTS, N_DOF, N_ELEM, TYRE_ELEMENTS

# Why the decorators look like this (measured with bench/bench_sim.py):
# - error_model="numpy": no ZeroDivisionError checks, so no exception status to test
#   after every call (the Python error model nearly doubled the right-hand-side cost);
# - _nrt=False on the functions called inside the step loop: they allocate nothing, and
#   without the numba runtime there is no atomic reference counting of their array
#   arguments on every call, which otherwise cost more than the physics itself.

# ---- state layout -----------------------------------------------------------------
X_PHI = 0
X_W = N_DOF
X_GOV = 2 * N_DOF
X_EN = X_GOV + 1  # engine work, slip loss, damper loss, road loss
X_V = X_EN + 4  # vehicle speed of the LH / RH half-mass [m/s] (tyre slip on)
X_U = X_V + 2  # tread deflection LH / RH [m]: the transient slip is u / relaxation length
X_DFZ = X_U + 2  # load transferred off the driven axle [N] (follows the acceleration by the body pitch)
X_DFZ_RATE = X_DFZ + 1  # its rate [N/s]
X_EN_TYRE = X_DFZ_RATE + 1  # work done into the two contact patches [J]
N_X = X_EN_TYRE + 1

# ---- discrete state -----------------------------------------------------------------
Z_CLAMP = 0  # clamp load [N]
Z_STUCK = 1  # 1.0 when the clutch is in the stick window carrying <= static capacity
Z_LOCK_T = 2  # time of the latest slip -> stick transition [s] (-1 = never)
Z_BREAKAWAY = 3  # stick -> slip transitions after the first lock-up
Z_NREC = 4  # rows written to the record buffer
Z_DIVERGED = 5  # 1.0 once the state is no longer finite
N_Z = 6

# ---- inputs -------------------------------------------------------------------------
U_PEDAL = 0  # 0..1, 1 = pedal fully down (clutch open)
U_THROTTLE = 1  # 0..1
N_U = 2

# ---- packed parameter vector ``p`` -------------------------------------------------
# One flat float64 array: passing a single array into the compiled functions keeps
# the per-call overhead (reference counting of every array argument) out of the hot
# loop; a tuple of 14 arrays made each right-hand-side call ~10x slower.
(SC_FACES_R, SC_MU_S, SC_MU_K, SC_MU_GRAD, SC_REFF, SC_FMAX, SC_WINDOW, SC_RATE,
 SC_J1, SC_J2, SC_FRIC0, SC_FRIC1, SC_IDLE_W, SC_IDLE_KP, SC_IDLE_FF,
 SC_GOV_W, SC_GOV_KP, SC_GOV_KI, SC_ROLL_N, SC_GRADE_N, SC_AERO_K, SC_V0,
 SC_R, SC_VEPS, SC_DMP_KSTOP, SC_N_DMP, SC_N_FL, SC_N_REL, SC_LAW,
 # tyre-road contact: SC_SLIP 1.0 = brush-model slip on, 0.0 = rolling without slip
 SC_SLIP, SC_MU_ROAD, SC_SIGMA, SC_FZ_L, SC_FZ_R, SC_KP_L, SC_KP_R,
 SC_INV_MV, SC_LT_GAIN, SC_PITCH_W2, SC_PITCH_2ZW) = range(40)
N_SC = 40
P_INVJ = N_SC  # 1/J per inertia
P_ER = P_INVJ + N_DOF  # element ratio (signed for the gear; 1 for ungeared)
P_EK = P_ER + N_ELEM  # element stiffness (the damper uses its table instead)
P_EC = P_EK + N_ELEM  # element damping
P_EBL = P_EC + N_ELEM  # element half-backlash [rad]
P_TABLES = P_EBL + N_ELEM  # damper (x, T), full load (w, T), release (pedal, fraction)

# clutch slip-torque laws (SC_LAW): what the interface carries outside the stick window
LAW_ENGINE_LIMITED = 0.0  # the study's: the engine torque at the driver's demand, limited to mu_k capacity
LAW_CAPACITY = 1.0  # the textbook one: the full kinetic capacity

# topology is fixed: element end indices are compile-time constants
EA = tuple(el.a for el in ELEMENTS)
EB = tuple(el.b for el in ELEMENTS)

# ---- record channels ------------------------------------------------------------------
CH_T = 0
CH_PHI = 1
CH_W = CH_PHI + N_DOF
CH_NET = CH_W + N_DOF  # net torque J*alpha on each inertia
CH_ET = CH_NET + N_DOF  # element torques (spring + damper)
CH_ED = CH_ET + N_ELEM  # element deflections phi_a - r*phi_b
CH_CLUTCH = CH_ED + N_ELEM
CH_SLIP = CH_CLUTCH + 1
CH_CAPK = CH_SLIP + 1
CH_CAPS = CH_CAPK + 1
CH_STUCK = CH_CAPS + 1
CH_CLAMP = CH_STUCK + 1
CH_TE = CH_CLAMP + 1
CH_THR = CH_TE + 1
CH_TDRV = CH_THR + 1  # engine torque at the driver's demand (before the speed governor)
CH_EN = CH_TDRV + 1
CH_VEH = CH_EN + 4  # vehicle speed LH/RH [m/s] (no slip: wheel speed x radius)
CH_FX = CH_VEH + 2  # longitudinal tyre force LH/RH [N] (no slip: tyre torque / radius)
CH_KAPPA = CH_FX + 2  # transient slip ratio LH/RH (no slip: 0)
CH_FZ = CH_KAPPA + 2  # wheel load LH/RH [N] (no slip: half the vehicle's weight)
CH_EN_TYRE = CH_FZ + 2  # contact-patch work [J]
N_CH = CH_EN_TYRE + 1

# aux outputs of one right-hand-side evaluation (A_FX_L .. A_FZ_R: written when the tyres may slip)
(A_CLUTCH, A_SLIP, A_CAPK, A_CAPS, A_STUCK, A_TE, A_THR, A_TDRV,
 A_FX_L, A_FX_R, A_KAPPA_L, A_KAPPA_R, A_FZ_L, A_FZ_R) = range(14)
N_AUX = 14

# peaks table: rows = elements + clutch; cols = max, t_max, min, t_min
N_PEAK_ROWS = N_ELEM + 1


class Plant(NamedTuple):
    """Numeric form of a parameter set for one gear (Python side; see :func:`pack`)."""

    inv_j: np.ndarray  # 1/J per inertia [1/(kg m^2)]
    er: np.ndarray  # element ratio (1 for ungeared)
    ek: np.ndarray  # element stiffness [N m/rad] (damper: unused, table instead)
    ec: np.ndarray  # element damping [N m s/rad]
    ebl: np.ndarray  # element half-backlash [rad]
    dmp_x: np.ndarray  # damper table deflection [rad], increasing
    dmp_t: np.ndarray  # damper table torque [N m]
    fl_w: np.ndarray  # full-load curve speed [rad/s]
    fl_t: np.ndarray  # full-load torque [N m]
    rel_p: np.ndarray  # release curve pedal [0..1]
    rel_f: np.ndarray  # release curve clamp fraction [0..1]
    sc: np.ndarray  # scalars, SC_* indices


def pack(plant: Plant) -> np.ndarray:
    """The flat parameter vector the compiled kernel reads."""
    sc = plant.sc.copy()
    sc[SC_N_DMP] = plant.dmp_x.size
    sc[SC_N_FL] = plant.fl_w.size
    sc[SC_N_REL] = plant.rel_p.size
    parts = [sc, plant.inv_j, plant.er, plant.ek, plant.ec, plant.ebl,
             plant.dmp_x, plant.dmp_t, plant.fl_w, plant.fl_t, plant.rel_p, plant.rel_f]
    return np.ascontiguousarray(np.concatenate(parts), dtype=np.float64)


@njit(cache=True, error_model="numpy", _nrt=False)
def _sat(v):
    """Linear saturation to -1..1 (a sign function with a soft zero)."""
    if v > 1.0:
        return 1.0
    if v < -1.0:
        return -1.0
    return v


@njit(cache=True, error_model="numpy", _nrt=False)
def interp(x, p, o, n):
    """np.interp of scalar x on the table p[o:o+n] (xs) / p[o+n:o+2n] (ys), clamped."""
    if x <= p[o]:
        return p[o + n]
    if x >= p[o + n - 1]:
        return p[o + 2 * n - 1]
    i = o + 1
    while p[i] < x:
        i += 1
    x0 = p[i - 1]
    y0 = p[i - 1 + n]
    return y0 + (p[i + n] - y0) * (x - x0) / (p[i] - x0)


@njit(cache=True, error_model="numpy", _nrt=False)
def _tables(p):
    """Offsets of the damper, full-load and release tables in p."""
    o_dmp = P_TABLES
    o_fl = o_dmp + 2 * int(p[SC_N_DMP])
    o_rel = o_fl + 2 * int(p[SC_N_FL])
    return o_dmp, o_fl, o_rel


@njit(cache=True, error_model="numpy", _nrt=False)
def clamp_target_n(pedal, p):
    """The clamp load [N] the release system heads for at a pedal position (clipped to 0..1)."""
    _, _, o_rel = _tables(p)
    return p[SC_FMAX] * interp(min(max(pedal, 0.0), 1.0), p, o_rel, int(p[SC_N_REL]))


@njit(cache=True, error_model="numpy", _nrt=False)
def damper_torque(d, p):
    """Piecewise-linear damper characteristic, stop stiffness beyond the table."""
    o = P_TABLES
    n = int(p[SC_N_DMP])
    if d >= p[o + n - 1]:
        return p[o + 2 * n - 1] + p[SC_DMP_KSTOP] * (d - p[o + n - 1])
    if d <= p[o]:
        return p[o + n] + p[SC_DMP_KSTOP] * (d - p[o])
    return interp(d, p, o, n)


@njit(cache=True, error_model="numpy", _nrt=False)
def governor_demand(w1, gov_int, p):
    """Throttle the speed governor (PI on engine speed) asks for, 0..1."""
    u_gov = p[SC_GOV_KP] * (p[SC_GOV_W] - w1) + gov_int
    return min(max(u_gov, 0.0), 1.0)


@njit(cache=True, error_model="numpy", _nrt=False)
def engine_torque(w1, throttle, gov_int, p):
    """Engine torque on J1, the effective throttle after the governors, the speed
    governor's demand, and the torque at the driver's demand.

    The driver's-demand torque is what the engine delivers at the pedal throttle (never
    below what the idle controller asks) and the current speed, before the speed
    governor (launch limiter) trims it: the torque the study's clutch law transmits.
    """
    _, o_fl, _ = _tables(p)
    t_full = interp(w1, p, o_fl, int(p[SC_N_FL]))
    t_fric = (p[SC_FRIC0] + p[SC_FRIC1] * abs(w1)) * _sat(w1)
    u_gov = governor_demand(w1, gov_int, p)
    u_idle = p[SC_IDLE_KP] * (p[SC_IDLE_W] - w1) + p[SC_IDLE_FF]
    u_idle = min(max(u_idle, 0.0), 1.0)
    u = max(min(throttle, u_gov), u_idle)
    t_driver = max(throttle, u_idle) * t_full - t_fric
    return u * t_full - t_fric, u, u_gov, t_driver


@njit(cache=True, error_model="numpy", _nrt=False)
def slip_torque(slip, cap_k, t_driver, p):
    """Torque the slipping interface carries, signed with the slip (outside the stick window)."""
    t = cap_k
    if p[SC_LAW] == LAW_ENGINE_LIMITED:
        # the study's law: the interface passes on the engine's torque, up to its
        # capacity; magnitude, so the friction torque always opposes the slip
        t = min(cap_k, abs(t_driver))
    return t if slip > 0.0 else -t


@njit(cache=True, error_model="numpy", _nrt=False)
def kinetic_mu(slip, p):
    """mu_k at a slip speed [rad/s] (linear in the sliding speed Vs = slip x radius, >= 0)."""
    mu_k = p[SC_MU_K] + p[SC_MU_GRAD] * abs(slip) * p[SC_REFF]
    return mu_k if mu_k > 0.0 else 0.0


@njit(cache=True, error_model="numpy", _nrt=False)
def governor_integrates(w1, gov_int, throttle, u_gov, p):
    """Conditional integration (anti-windup): the integral stops while its push is clamped."""
    err = p[SC_GOV_W] - w1
    if err > 0.0 and (gov_int >= 1.0 or u_gov >= 1.0 or throttle < u_gov):
        return False
    if err < 0.0 and (gov_int <= 0.0 or u_gov <= 0.0):
        return False
    return True


@njit(cache=True, error_model="numpy", _nrt=False)
def governor_rate(w1, gov_int, throttle, u_gov, p):
    """d/dt of the speed governor's integral [1/s]."""
    if governor_integrates(w1, gov_int, throttle, u_gov, p):
        return p[SC_GOV_KI] * (p[SC_GOV_W] - w1)
    return 0.0


@njit(cache=True, error_model="numpy", _nrt=False)
def _coupling(d, dv, k, c, bl):
    """Spring-damper with a dead band of half-width bl: (torque, damper power)."""
    if d > bl:
        t = k * (d - bl) + c * dv
    elif d < -bl:
        t = k * (d + bl) + c * dv
    else:
        return 0.0, 0.0  # inside the dead band: no contact, no spring, no damper
    return t, c * dv * dv


@njit(cache=True, error_model="numpy", _nrt=False)
def _road_force(v, p):
    """Rolling + aerodynamic + climbing resistance of one side [N] at vehicle speed v."""
    rel = v - p[SC_V0]
    return p[SC_ROLL_N] * _sat(v / p[SC_VEPS]) + p[SC_AERO_K] * rel * abs(rel) + p[SC_GRADE_N]


@njit(cache=True, error_model="numpy", _nrt=False)
def _road_torque(w, p):
    """The road loads of one side as a torque at J10 (rolling without slip)."""
    R = p[SC_R]
    return _road_force(w * R, p) * R


@njit(cache=True, error_model="numpy", _nrt=False)
def tyre_force(kappa, mu_fz, peak_slip):
    """Brush-model longitudinal tyre force [N] at slip ratio ``kappa``.

    With s = |kappa| / peak_slip the force is mu_fz * (1 - (1 - s)^3) up to s = 1 and
    mu_fz beyond: the theoretical brush model (parabolic contact pressure, one friction
    coefficient), whose slip stiffness 3 * mu_fz / peak_slip is set by the peak slip.
    """
    s = abs(kappa) / peak_slip
    if s >= 1.0:
        f = mu_fz  # the whole contact patch slides
    else:
        r = 1.0 - s
        f = mu_fz * (1.0 - r * r * r)
    return f if kappa >= 0.0 else -f


@njit(cache=True, error_model="numpy", _nrt=False)
def tread_contact(u, v_roll, v, mu_fz, peak_slip, sigma):
    """Force, tread-deflection rate and transient slip of one contact patch.

    ``u`` is the tread's longitudinal deflection, ``v_roll`` = omega10 * R the belt's
    rolling speed, ``v`` the vehicle's. The tread follows the slip over the relaxation
    length sigma: du/dt = (v_roll - v) - V * u / sigma with V = max(|v|, |v_roll|), so
    the transient slip u / sigma settles on (v_roll - v) / V, the slip ratio that stays
    within -1..1 (locked wheel -1, wheel spinning at standstill +1), and at standstill
    the tread is a spring instead of an infinitely stiff slip law.
    """
    kappa = u / sigma
    vref = max(abs(v), abs(v_roll))
    return tyre_force(kappa, mu_fz, peak_slip), (v_roll - v) - vref * kappa, kappa


@njit(cache=True, error_model="numpy", _nrt=False)
def deriv(x, dx, clamp_n, throttle, p, elem_t, aux):
    """dx/dt for state x with clamp load and throttle held; fills element torques.

    Written out per element and per inertia (no index loops, every read before any
    write) so the compiler keeps the state in registers: ~4x faster than the loop form.
    """
    # angles and speeds, named as the paper's inertias
    f1, f2, f3, f4, f5, f6, f7 = x[0], x[1], x[2], x[3], x[4], x[5], x[6]
    f8l, f8r, f9l, f9r, f10l, f10r = x[7], x[8], x[9], x[10], x[11], x[12]
    w1, w2, w3, w4, w5, w6, w7 = x[13], x[14], x[15], x[16], x[17], x[18], x[19]
    w8l, w8r, w9l, w9r, w10l, w10r = x[20], x[21], x[22], x[23], x[24], x[25]
    i1 = p[P_ER + 1]  # gear ratio, signed (reverse < 0)
    ifd = p[P_ER + 4]

    # --- couplings (element torque = spring + damper, on the driving side) ------------
    c_dmp = p[P_EC]
    t_dmp = damper_torque(f2 - f3, p) + c_dmp * (w2 - w3)  # damper always in contact
    q = c_dmp * (w2 - w3) * (w2 - w3)
    t_gear, q1 = _coupling(f3 - i1 * f4, w3 - i1 * w4, p[P_EK + 1], p[P_EC + 1], p[P_EBL + 1])
    t_syn, q2 = _coupling(f4 - f5, w4 - w5, p[P_EK + 2], p[P_EC + 2], p[P_EBL + 2])
    t_out, q3 = _coupling(f5 - f6, w5 - w6, p[P_EK + 3], p[P_EC + 3], p[P_EBL + 3])
    t_fd, q4 = _coupling(f6 - ifd * f7, w6 - ifd * w7, p[P_EK + 4], p[P_EC + 4], p[P_EBL + 4])
    t_spl, q5 = _coupling(f7 - f8l, w7 - w8l, p[P_EK + 5], p[P_EC + 5], p[P_EBL + 5])
    t_spr, q6 = _coupling(f7 - f8r, w7 - w8r, p[P_EK + 6], p[P_EC + 6], p[P_EBL + 6])
    t_shl, q7 = _coupling(f8l - f9l, w8l - w9l, p[P_EK + 7], p[P_EC + 7], p[P_EBL + 7])
    t_shr, q8 = _coupling(f8r - f9r, w8r - w9r, p[P_EK + 8], p[P_EC + 8], p[P_EBL + 8])
    t_tyl, q9 = _coupling(f9l - f10l, w9l - w10l, p[P_EK + 9], p[P_EC + 9], p[P_EBL + 9])
    t_tyr, q10 = _coupling(f9r - f10r, w9r - w10r, p[P_EK + 10], p[P_EC + 10], p[P_EBL + 10])
    damp_power = q + q1 + q2 + q3 + q4 + q5 + q6 + q7 + q8 + q9 + q10

    # --- engine ----------------------------------------------------------------------
    t_eng, u, u_gov, t_drv = engine_torque(w1, throttle, x[X_GOV], p)

    # --- clutch (Karnopp stick-slip) ------------------------------------------------------
    slip = w1 - w2
    cap_s = p[SC_FACES_R] * p[SC_MU_S] * clamp_n
    cap_k = p[SC_FACES_R] * kinetic_mu(slip, p) * clamp_n
    stuck = 0.0
    if abs(slip) < p[SC_WINDOW]:
        # the torque that keeps flywheel and plate at equal acceleration:
        # (t_eng - T)/J1 = (T - t_dmp)/J2
        j1 = p[SC_J1]
        j2 = p[SC_J2]
        t_need = (j2 * t_eng + j1 * t_dmp) / (j1 + j2)
        if abs(t_need) <= cap_s:
            t_cl = t_need
            stuck = 1.0
        elif t_need > 0.0:
            t_cl = cap_s
        else:
            t_cl = -cap_s
    else:
        t_cl = slip_torque(slip, cap_k, t_drv, p)

    # --- tyre-road contact and road loads ---------------------------------------------------
    R = p[SC_R]
    if p[SC_SLIP] == 0.0:
        # rolling without slip: the vehicle's mass is part of J10, the road loads act there
        t_rdl = _road_torque(w10l, p)
        t_rdr = _road_torque(w10r, p)
        road_power = t_rdl * w10l + t_rdr * w10r
        dx[X_V] = 0.0  # the contact states are not used (nor the aux contact entries)
        dx[X_V + 1] = 0.0
        dx[X_U] = 0.0
        dx[X_U + 1] = 0.0
        dx[X_DFZ] = 0.0
        dx[X_DFZ_RATE] = 0.0
        dx[X_EN_TYRE] = 0.0
    else:
        # brush-model slip: J10 is the tyre belt alone; the tyre force drives the half-mass
        vl = x[X_V]
        vr = x[X_V + 1]
        dfz = x[X_DFZ]
        fzl = max(p[SC_FZ_L] - 0.5 * dfz, 0.0)
        fzr = max(p[SC_FZ_R] - 0.5 * dfz, 0.0)
        vrl = w10l * R
        vrr = w10r * R
        fxl, dul, kl = tread_contact(x[X_U], vrl, vl, p[SC_MU_ROAD] * fzl, p[SC_KP_L], p[SC_SIGMA])
        fxr, dur, kr = tread_contact(x[X_U + 1], vrr, vr, p[SC_MU_ROAD] * fzr, p[SC_KP_R], p[SC_SIGMA])
        f_rdl = _road_force(vl, p)
        f_rdr = _road_force(vr, p)
        t_rdl = fxl * R  # the road's reaction on the belt
        t_rdr = fxr * R
        road_power = f_rdl * vl + f_rdr * vr
        dvl = (fxl - f_rdl) * p[SC_INV_MV]
        dvr = (fxr - f_rdr) * p[SC_INV_MV]
        dx[X_V] = dvl
        dx[X_V + 1] = dvr
        dx[X_U] = dul
        dx[X_U + 1] = dur
        # load transfer: the body pitches on its suspension (a damped mode) towards the
        # quasi-static m a h / L, so the front axle unloads late in a snap-start
        dfz_rate = x[X_DFZ_RATE]
        dx[X_DFZ] = dfz_rate
        dx[X_DFZ_RATE] = p[SC_PITCH_W2] * (p[SC_LT_GAIN] * 0.5 * (dvl + dvr) - dfz) - p[SC_PITCH_2ZW] * dfz_rate
        dx[X_EN_TYRE] = fxl * (vrl - vl) + fxr * (vrr - vr)
        aux[A_FX_L] = fxl
        aux[A_FX_R] = fxr
        aux[A_KAPPA_L] = kl
        aux[A_KAPPA_R] = kr
        aux[A_FZ_L] = fzl
        aux[A_FZ_R] = fzr

    # --- equations of motion: J * dw/dt = sum of torques ----------------------------------
    for i in range(N_DOF):
        dx[X_PHI + i] = x[X_W + i]
    ij = P_INVJ
    dx[X_W + 0] = (t_eng - t_cl) * p[ij + 0]
    dx[X_W + 1] = (t_cl - t_dmp) * p[ij + 1]
    dx[X_W + 2] = (t_dmp - t_gear) * p[ij + 2]
    dx[X_W + 3] = (i1 * t_gear - t_syn) * p[ij + 3]
    dx[X_W + 4] = (t_syn - t_out) * p[ij + 4]
    dx[X_W + 5] = (t_out - t_fd) * p[ij + 5]
    dx[X_W + 6] = (ifd * t_fd - t_spl - t_spr) * p[ij + 6]
    dx[X_W + 7] = (t_spl - t_shl) * p[ij + 7]
    dx[X_W + 8] = (t_spr - t_shr) * p[ij + 8]
    dx[X_W + 9] = (t_shl - t_tyl) * p[ij + 9]
    dx[X_W + 10] = (t_shr - t_tyr) * p[ij + 10]
    dx[X_W + 11] = (t_tyl - t_rdl) * p[ij + 11]
    dx[X_W + 12] = (t_tyr - t_rdr) * p[ij + 12]

    # --- speed governor integral with anti-windup ------------------------------------------
    dx[X_GOV] = governor_rate(w1, x[X_GOV], throttle, u_gov, p)

    # --- energy flows ------------------------------------------------------------------------
    dx[X_EN + 0] = t_eng * w1
    dx[X_EN + 1] = t_cl * slip
    dx[X_EN + 2] = damp_power
    dx[X_EN + 3] = road_power

    elem_t[0] = t_dmp
    elem_t[1] = t_gear
    elem_t[2] = t_syn
    elem_t[3] = t_out
    elem_t[4] = t_fd
    elem_t[5] = t_spl
    elem_t[6] = t_spr
    elem_t[7] = t_shl
    elem_t[8] = t_shr
    elem_t[9] = t_tyl
    elem_t[10] = t_tyr
    aux[A_CLUTCH] = t_cl
    aux[A_SLIP] = slip
    aux[A_CAPK] = cap_k
    aux[A_CAPS] = cap_s
    aux[A_STUCK] = stuck
    aux[A_TE] = t_eng
    aux[A_THR] = u
    aux[A_TDRV] = t_drv


@njit(cache=True, error_model="numpy", _nrt=False)
def _record(rec, row, t, x, k1, p, elem_t, aux):
    rec[row, CH_T] = t
    for i in range(N_DOF):
        rec[row, CH_PHI + i] = x[X_PHI + i]
        rec[row, CH_W + i] = x[X_W + i]
        rec[row, CH_NET + i] = k1[X_W + i] / p[P_INVJ + i]
    for e in range(N_ELEM):
        rec[row, CH_ET + e] = elem_t[e]
        rec[row, CH_ED + e] = x[X_PHI + EA[e]] - p[P_ER + e] * x[X_PHI + EB[e]]
    rec[row, CH_CLUTCH] = aux[A_CLUTCH]
    rec[row, CH_SLIP] = aux[A_SLIP]
    rec[row, CH_CAPK] = aux[A_CAPK]
    rec[row, CH_CAPS] = aux[A_CAPS]
    rec[row, CH_STUCK] = aux[A_STUCK]
    rec[row, CH_CLAMP] = aux[A_CAPS] / (p[SC_FACES_R] * p[SC_MU_S])
    rec[row, CH_TE] = aux[A_TE]
    rec[row, CH_THR] = aux[A_THR]
    rec[row, CH_TDRV] = aux[A_TDRV]
    for i in range(4):
        rec[row, CH_EN + i] = x[X_EN + i]
    if p[SC_SLIP] == 0.0:
        # rolling without slip: the car moves with the belts, the tyre force is the tyre torque / R
        R = p[SC_R]
        rec[row, CH_VEH] = x[X_W + 11] * R
        rec[row, CH_VEH + 1] = x[X_W + 12] * R
        rec[row, CH_FX] = elem_t[TYRE_ELEMENTS[0]] / R
        rec[row, CH_FX + 1] = elem_t[TYRE_ELEMENTS[1]] / R
        rec[row, CH_KAPPA] = 0.0
        rec[row, CH_KAPPA + 1] = 0.0
        rec[row, CH_FZ] = p[SC_FZ_L]
        rec[row, CH_FZ + 1] = p[SC_FZ_R]
    else:
        rec[row, CH_VEH] = x[X_V]
        rec[row, CH_VEH + 1] = x[X_V + 1]
        rec[row, CH_FX] = aux[A_FX_L]
        rec[row, CH_FX + 1] = aux[A_FX_R]
        rec[row, CH_KAPPA] = aux[A_KAPPA_L]
        rec[row, CH_KAPPA + 1] = aux[A_KAPPA_R]
        rec[row, CH_FZ] = aux[A_FZ_L]
        rec[row, CH_FZ + 1] = aux[A_FZ_R]
    rec[row, CH_EN_TYRE] = x[X_EN_TYRE]


@njit(cache=True, error_model="numpy")
def advance(x, z, u, n_steps, step0, h, p, rec, rec_every, peaks, out_row):
    """Advance ``n_steps`` RK4 steps of size ``h`` from global step index ``step0``.

    Inputs ``u`` are held over the call. When ``rec_every > 0`` a row is written to
    ``rec`` at every global step index divisible by it. ``peaks`` tracks max/min
    element and clutch torque at every step. ``out_row`` receives one record row of
    the final state (the live output). Returns the number of steps taken (fewer
    than asked only if the state diverged).
    """
    # the contact states only move when the tyres may slip: leave them out of the sums otherwise
    nx = N_X if p[SC_SLIP] != 0.0 else X_V
    k1 = np.empty(N_X)
    k2 = np.empty(N_X)
    k3 = np.empty(N_X)
    k4 = np.empty(N_X)
    xt = x.copy()  # the contact entries keep the state's values when they are not integrated
    elem_t = np.empty(N_ELEM)
    scratch_t = np.empty(N_ELEM)
    aux = np.empty(N_AUX)
    scratch_aux = np.empty(N_AUX)

    throttle = min(max(u[U_THROTTLE], 0.0), 1.0)
    clamp_target = clamp_target_n(u[U_PEDAL], p)
    dF = p[SC_RATE] * h
    half = 0.5 * h
    sixth = h / 6.0

    for s in range(n_steps):
        step = step0 + s
        t = step * h
        # release system: rate-limited clamp load, held through the RK4 stages
        F = z[Z_CLAMP]
        F += min(max(clamp_target - F, -dF), dF)
        z[Z_CLAMP] = F

        deriv(x, k1, F, throttle, p, elem_t, aux)
        _bookkeeping(z, peaks, elem_t, aux, t)
        if rec_every > 0 and step % rec_every == 0:
            row = int(z[Z_NREC])
            if row < rec.shape[0]:
                _record(rec, row, t, x, k1, p, elem_t, aux)
                z[Z_NREC] = row + 1

        for i in range(nx):
            xt[i] = x[i] + half * k1[i]
        deriv(xt, k2, F, throttle, p, scratch_t, scratch_aux)
        for i in range(nx):
            xt[i] = x[i] + half * k2[i]
        deriv(xt, k3, F, throttle, p, scratch_t, scratch_aux)
        for i in range(nx):
            xt[i] = x[i] + h * k3[i]
        deriv(xt, k4, F, throttle, p, scratch_t, scratch_aux)
        total = 0.0
        for i in range(nx):
            x[i] += sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            total += x[i]
        if not np.isfinite(total):  # any NaN/inf in the state makes the sum non-finite
            z[Z_DIVERGED] = 1.0
            return s + 1

    # live output: the state at the end of the chunk
    deriv(x, k1, z[Z_CLAMP], throttle, p, elem_t, aux)
    _record(out_row, 0, (step0 + n_steps) * h, x, k1, p, elem_t, aux)
    return n_steps


@njit(cache=True, error_model="numpy", _nrt=False)
def _bookkeeping(z, peaks, elem_t, aux, t):
    for e in range(N_ELEM + 1):
        v = elem_t[e] if e < N_ELEM else aux[A_CLUTCH]
        if v > peaks[e, 0]:
            peaks[e, 0] = v
            peaks[e, 1] = t
        if v < peaks[e, 2]:
            peaks[e, 2] = v
            peaks[e, 3] = t
    stuck = aux[A_STUCK]
    was = z[Z_STUCK]
    if stuck > 0.5 and was < 0.5:
        z[Z_LOCK_T] = t
    elif stuck < 0.5 and was > 0.5:
        z[Z_BREAKAWAY] += 1.0
    z[Z_STUCK] = stuck
