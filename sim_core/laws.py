"""The element laws of the driveline, each written once as a compiled function.

Every law takes plain numbers (its parameters are fetched by the caller), so one function
serves the scalar right-hand side of RK4 (:mod:`kernel`), the lock-step batch
(:mod:`vector`, called inside its loop over the variants) and the fast integrator
(:mod:`implicit`); the generated kernels (:mod:`codegen`) call them element by element.
Laws that the batch evaluates in its vectorised loop are written branch-free (selects):
``a if c else b`` of two plain values, never an early return.

Below the compiled functions: the *law descriptors* (:data:`COUPLING_LAWS`), the Python
record of what each coupling law needs (its parameters, the compiled functions of each
integrator, its linearised stiffness, its elastic energy) and its plain-numpy twin for the
independent solve_ivp path (:mod:`reference`). A new coupling law is one compiled
function set plus one descriptor here; no integrator file changes (docs/architecture.md).

Why the decorators look like this (measured with bench/bench_sim.py):
- error_model="numpy": no ZeroDivisionError checks, so no exception status to test
  after every call (the Python error model nearly doubled the right-hand-side cost);
- _nrt=False: they allocate nothing, and without the numba runtime there is no atomic
  reference counting of array arguments on every call.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numba import njit

from . import jitcache  # noqa: F401  (before any @njit(cache=True): content-keyed kernel cache)

jit = njit(cache=True, error_model="numpy", _nrt=False)

# clutch slip-torque laws: what the interface carries outside the stick window
LAW_ENGINE_LIMITED = 0.0  # the study's: the engine torque at the driver's demand, limited to mu_k capacity
LAW_CAPACITY = 1.0  # the textbook one: the full kinetic capacity


# -- helpers ----------------------------------------------------------------------------------
@jit
def sat(v):
    """Linear saturation to -1..1 (a sign function with a soft zero)."""
    return min(max(v, -1.0), 1.0)


@jit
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


@jit
def table_spring(d, p, o, n, k_stop):
    """A piecewise-linear spring characteristic (table p[o:o+2n]) with a stop of stiffness
    ``k_stop`` beyond either end."""
    if d >= p[o + n - 1]:
        return p[o + 2 * n - 1] + k_stop * (d - p[o + n - 1])
    if d <= p[o]:
        return p[o + n] + k_stop * (d - p[o])
    return interp(d, p, o, n)


# -- couplings: (torque, damper power) at deflection d and its rate dv -----------------------
@jit
def lash(d, dv, k, c, bl):
    """Spring-damper with a dead band of half-width bl (bl = 0: no lash). No torque, no
    damper, inside the dead band."""
    contact = d > bl or d < -bl
    t = (k * (d - bl) + c * dv if d > bl else k * (d + bl) + c * dv) if contact else 0.0
    return t, (c * dv * dv if contact else 0.0)


@jit
def table_damper(dv, spring, c):
    """A spring whose torque ``spring`` came from its table, and a damper always in contact."""
    return spring + c * dv, c * dv * dv


@jit
def cubic(d, dv, k, k3, c):
    """Spring with a linear and a cubic term, T = k d + k3 d^3, and a damper."""
    return k * d + k3 * d * d * d + c * dv, c * dv * dv


@jit
def kerb(d, dv, k, c, gap, side):
    """A contact that only pushes (a kerb, a stop): in contact once side * d > gap, a spring
    on the overlap and a damper acting only while the overlap grows (so the torque is
    continuous at the turn-around and never pulls). ``side`` +1: contact on the positive
    side of d, -1: the negative. Damper power: the torque's work beyond the spring's."""
    over = side * d - gap
    rate = side * dv
    closing = rate if rate > 0.0 else 0.0
    contact = over > 0.0
    t = side * (k * over + c * closing) if contact else 0.0
    return t, (c * closing * rate if contact else 0.0)


# -- engine: full-load map x throttle - friction, idle and speed governors --------------------
@jit
def governor_demand(w1, gi, kp, w_set):
    """Throttle the speed governor (PI on engine speed) asks for, 0..1."""
    return min(max(kp * (w_set - w1) + gi, 0.0), 1.0)


@jit
def engine(w1, throttle, gi, t_full, fric0, fric1, gov_kp, gov_w, idle_kp, idle_w, idle_ff):
    """Engine torque on J1, the effective throttle after the governors, the speed
    governor's demand, and the torque at the driver's demand (``t_full``: the full-load
    torque at w1).

    The driver's-demand torque is what the engine delivers at the pedal throttle (never
    below what the idle controller asks) and the current speed, before the speed
    governor (launch limiter) trims it: the torque the study's clutch law transmits.
    """
    t_fric = (fric0 + fric1 * abs(w1)) * sat(w1)
    u_gov = governor_demand(w1, gi, gov_kp, gov_w)
    u_idle = min(max(idle_kp * (idle_w - w1) + idle_ff, 0.0), 1.0)
    u = max(min(throttle, u_gov), u_idle)
    t_driver = max(throttle, u_idle) * t_full - t_fric
    return u * t_full - t_fric, u, u_gov, t_driver


@jit
def governor_integrates(w1, gi, throttle, u_gov, w_set):
    """Conditional integration (anti-windup): the integral stops while its push is clamped."""
    err = w_set - w1
    hold = (err > 0.0 and (gi >= 1.0 or u_gov >= 1.0 or throttle < u_gov)) or \
        (err < 0.0 and (gi <= 0.0 or u_gov <= 0.0))
    return not hold


@jit
def governor_rate(w1, gi, throttle, u_gov, w_set, ki):
    """d/dt of the speed governor's integral [1/s]."""
    return ki * (w_set - w1) if governor_integrates(w1, gi, throttle, u_gov, w_set) else 0.0


# -- clutch: Karnopp stick-slip, the slip-torque laws -----------------------------------------
@jit
def kinetic_mu(slip, mu_k, grad, reff):
    """mu_k at a slip speed [rad/s] (linear in the sliding speed Vs = slip x radius, >= 0)."""
    mu = mu_k + grad * abs(slip) * reff
    return mu if mu > 0.0 else 0.0


@jit
def slip_torque(slip, cap_k, t_driver, law):
    """Torque the slipping interface carries, signed with the slip (outside the stick window)."""
    t = min(cap_k, abs(t_driver)) if law == LAW_ENGINE_LIMITED else cap_k
    return t if slip > 0.0 else -t


@jit
def clutch(slip, clamp_n, f_a, f_b, faces_r, mu_s, mu_k, grad, reff, window, j_a, j_b, law, t_driver):
    """Karnopp's friction interface between its two inertias a (flywheel) and b (plate):
    (torque, stuck 0/1, kinetic capacity, static capacity).

    Inside the stick window it carries the torque that keeps both at equal acceleration,
    (f_a - T) / j_a = (T + f_b) / j_b with f_a, f_b the other torques on a and b, unless
    that exceeds the static capacity; outside, the slip-torque law."""
    cap_s = faces_r * mu_s * clamp_n
    cap_k = faces_r * kinetic_mu(slip, mu_k, grad, reff) * clamp_n
    t_need = (j_b * f_a - j_a * f_b) / (j_a + j_b)
    holds = abs(t_need) <= cap_s
    t_stick = t_need if holds else (cap_s if t_need > 0.0 else -cap_s)
    in_window = abs(slip) < window
    t_cl = t_stick if in_window else slip_torque(slip, cap_k, t_driver, law)
    return t_cl, (1.0 if (in_window and holds) else 0.0), cap_k, cap_s


# -- the thermal clutch: mu_k(Vs, T) and the lumped thermal network --------------------------
@jit
def _bracket(x, p, o, n):
    """(index i, weight w) of x on the increasing axis p[o:o+n], clamped: x ~ p[o+i] (1-w) + p[o+i+1] w."""
    if n < 2 or x <= p[o]:
        return 0, 0.0
    if x >= p[o + n - 1]:
        return n - 2, 1.0
    i = 0
    while p[o + i + 1] < x:
        i += 1
    return i, (x - p[o + i]) / (p[o + i + 1] - p[o + i])


@jit
def interp2(t, v, p, o_axes, nt, nv, o_mu):
    """Bilinear look-up of the table mu[i_t, i_v] (p[o_mu:], row by row) at temperature t and
    sliding speed v; the axes at p[o_axes:o_axes+nt] (temperatures) and after them the nv
    speeds; clamped at the table's edges (one speed: mu(T) alone)."""
    it, wt = _bracket(t, p, o_axes, nt)
    iv, wv = _bracket(v, p, o_axes + nt, nv)
    if nv < 2:
        return p[o_mu + it] * (1.0 - wt) + (p[o_mu + it + 1] * wt if nt > 1 else 0.0)
    r0 = o_mu + it * nv
    lo = p[r0 + iv] * (1.0 - wv) + p[r0 + iv + 1] * wv
    if nt < 2:
        return lo
    r1 = r0 + nv
    hi = p[r1 + iv] * (1.0 - wv) + p[r1 + iv + 1] * wv
    return lo * (1.0 - wt) + hi * wt


# the thermal element's numbers thermal_rates takes after the rises and the power, in order
THERMAL_PARAMS = ("facing_initial_c", "pressure_plate_initial_c", "flywheel_initial_c", "ambient_c", "facing_j_per_k",
                  "pressure_plate_j_per_k", "flywheel_j_per_k", "share_pressure_plate", "share_flywheel",
                  "facing_to_pressure_plate_w_per_k", "facing_to_flywheel_w_per_k", "facing_to_ambient_w_per_k",
                  "pressure_plate_to_ambient_w_per_k", "flywheel_to_ambient_w_per_k")


@jit
def thermal_rates(rf, rp, rw, power, f0, p0, w0, amb, cf, cp, cw, share_p, share_w, g_fp, g_fw, h_f, h_p, h_w):
    """The clutch's thermal network: d/dt of the temperature rises rf, rp, rw of facings,
    pressure plate and flywheel face over their initial f0, p0, w0, and the heat flow to
    ambient [W]. Each interface takes half the slip power, its metal side the share
    ``share_*`` (effusivity), the facing the rest; the facings conduct into both metals."""
    tf = f0 + rf
    tp = p0 + rp
    tw = w0 + rw
    half = 0.5 * power
    q_fp = g_fp * (tf - tp)
    q_fw = g_fw * (tf - tw)
    a_f = h_f * (tf - amb)
    a_p = h_p * (tp - amb)
    a_w = h_w * (tw - amb)
    d_f = (half * (1.0 - share_p) + half * (1.0 - share_w) - q_fp - q_fw - a_f) / cf
    d_p = (half * share_p + q_fp - a_p) / cp
    d_w = (half * share_w + q_fw - a_w) / cw
    return d_f, d_p, d_w, a_f + a_p + a_w


# -- road loads and the tyre-road contact -----------------------------------------------------
@jit
def road_force(v, v0, roll, veps, aero, grade):
    """Rolling + aerodynamic + climbing resistance of one side [N] at vehicle speed v."""
    rel = v - v0
    return roll * sat(v / veps) + aero * rel * abs(rel) + grade


@jit
def road_torque(w, r, v0, roll, veps, aero, grade):
    """The road loads of one side as a torque at the tyre belt (rolling without slip)."""
    return road_force(w * r, v0, roll, veps, aero, grade) * r


@jit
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


@jit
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


# -- the fast integrator's forms of the coupling laws (discrete gradients) --------------------
# force(d0, d1, pre, ...) -> (spring torque F, dF/dd1, damper coefficient acting, stays linear):
# F = (V(d1) - V(d0)) / (d1 - d0), the elastic work of a step equals the change of energy V.
# linear(d0, d1, nu1, pre, ...) -> (still on one linear piece, end torque, damper acting)
@jit
def lash_energy(d, k, bl):
    if d > bl:
        o = d - bl
    elif d < -bl:
        o = d + bl
    else:
        return 0.0
    return 0.5 * k * o * o


@jit
def lash_region(d, bl):
    """0: contact on the coast side, 1: inside the dead band, 2: contact on the drive side."""
    return 0 if d < -bl else (1 if d <= bl else 2)


@jit
def lash_secant(d0, d1, k, bl):
    """Discrete-gradient spring torque of a dead-band element and its d/d(d1)."""
    r0 = lash_region(d0, bl)
    r1 = lash_region(d1, bl)
    if r0 == r1:  # one linear piece: the secant is the torque at the mean deflection
        if r0 == 1:
            return 0.0, 0.0
        dm = 0.5 * (d0 + d1)
        return k * (dm - bl if r0 == 2 else dm + bl), 0.5 * k
    dd = d1 - d0
    f = (lash_energy(d1, k, bl) - lash_energy(d0, k, bl)) / dd
    t1 = k * (d1 - bl) if r1 == 2 else (k * (d1 + bl) if r1 == 0 else 0.0)
    return f, (t1 - f) / dd


@jit
def contact_fraction(d0, d1, bl):
    """Fraction of a step with d linear from d0 to d1 spent outside the dead band."""
    if bl <= 0.0:
        return 1.0
    in0 = -bl <= d0 <= bl
    in1 = -bl <= d1 <= bl
    if in0 and in1:
        return 0.0
    if not in0 and not in1 and d0 * d1 > 0.0:  # in contact on one side all the step
        return 1.0
    dd = d1 - d0
    if dd == 0.0:
        return 1.0 if abs(d0) > bl else 0.0
    ta = (-bl - d0) / dd
    tb = (bl - d0) / dd
    if ta > tb:
        ta, tb = tb, ta
    inside = min(tb, 1.0) - max(ta, 0.0)
    return 1.0 - inside if inside > 0.0 else 1.0


@jit
def lash_start(d0, k, c, bl):
    return 0.0


@jit
def lash_force(d0, d1, pre, k, c, bl):
    r0 = lash_region(d0, bl)
    if r0 == lash_region(d1, bl):  # one piece all the step (most steps): lash_force_any's numbers, short
        if r0 == 1:
            return 0.0, 0.0, (c if bl <= 0.0 else c * 0.0), True
        dm = 0.5 * (d0 + d1)
        return k * (dm - bl if r0 == 2 else dm + bl), 0.5 * k, c, True
    return lash_force_any(d0, d1, k, c, bl)


@jit
def lash_force_any(d0, d1, k, c, bl):
    """lash_force of any step, also one that crosses a piece boundary: a call, not inlined
    (the fast integrator inlines lash_force at every coupling; only its short case there)."""
    fel, kel = lash_secant(d0, d1, k, bl)
    linear = not (bl > 0.0 and lash_region(d0, bl) != lash_region(d1, bl))
    return fel, kel, c * contact_fraction(d0, d1, bl), linear


@jit
def lash_linear(d0, d1, nu1, pre, k, c, bl):
    reg = lash_region(d1, bl)
    if bl > 0.0 and lash_region(d0, bl) != reg:
        return False, 0.0, 0.0
    if reg == 1 and bl > 0.0:
        return True, 0.0, 0.0
    return True, k * (d1 - bl if reg == 2 else d1 + bl) + c * nu1, c


@jit
def table_segment(d, p, o, n, k_stop):
    """Index of the table piece holding d (0 and n = the stops), and its slope."""
    if d <= p[o]:
        return 0, k_stop
    if d >= p[o + n - 1]:
        return n, k_stop
    i = 1
    while p[o + i] < d:
        i += 1
    return i, (p[o + n + i] - p[o + n + i - 1]) / (p[o + i] - p[o + i - 1])


@jit
def table_piece_bounds(seg, p, o, n):
    """Deflection range of the table piece ``seg`` (see table_segment)."""
    lo = -np.inf if seg == 0 else p[o + seg - 1]
    hi = np.inf if seg == n else p[o + seg]
    return lo, hi


@jit
def table_work(d0, d1, p, o, n, k_stop):
    """Integral of the table characteristic from d0 to d1 (exact: piecewise linear)."""
    lo, hi, sign = d0, d1, 1.0
    if d1 < d0:
        lo, hi, sign = d1, d0, -1.0
    total = 0.0
    a = lo
    ta = table_spring(a, p, o, n, k_stop)
    for i in range(n + 1):  # walk the breakpoints between lo and hi
        b = hi if i == n else min(max(p[o + i], lo), hi)
        if b > a:
            tb = table_spring(b, p, o, n, k_stop)
            total += 0.5 * (ta + tb) * (b - a)
            a, ta = b, tb
    return sign * total


@jit
def table_start(d0, c, p, o, n, k_stop):
    """The table piece at the start of a step (most steps stay on it: no search per pass)."""
    seg, kseg = table_segment(d0, p, o, n, k_stop)
    lo, hi = table_piece_bounds(seg, p, o, n)
    return kseg, lo, hi, table_spring(d0, p, o, n, k_stop)


@jit
def table_force(d0, d1, pre, c, p, o, n, k_stop):
    kseg0, lo0, hi0, t_d0 = pre
    if lo0 <= d1 <= hi0:  # still on the start piece: the secant is the mean torque
        return t_d0 + 0.5 * kseg0 * (d1 - d0), 0.5 * kseg0, c, True
    return table_force_off(d0, d1, c, p, o, n, k_stop)


@jit
def table_force_off(d0, d1, c, p, o, n, k_stop):
    """table_force of a step that leaves its start piece; called, not inlined."""
    s0, k0 = table_segment(d0, p, o, n, k_stop)
    s1, _ = table_segment(d1, p, o, n, k_stop)
    if s0 == s1:
        return table_spring(0.5 * (d0 + d1), p, o, n, k_stop), 0.5 * k0, c, False
    dd = d1 - d0
    f = table_work(d0, d1, p, o, n, k_stop) / dd
    return f, (table_spring(d1, p, o, n, k_stop) - f) / dd, c, False


@jit
def table_linear(d0, d1, nu1, pre, c, p, o, n, k_stop):
    kseg0, lo0, hi0, t_d0 = pre
    if not lo0 <= d1 <= hi0:
        return False, 0.0, 0.0
    return True, t_d0 + kseg0 * (d1 - d0) + c * nu1, c


@jit
def cubic_start(d0, k, k3, c):
    return 0.0


@jit
def kerb_energy(d, k, gap, side):
    over = side * d - gap
    return 0.5 * k * over * over if over > 0.0 else 0.0


@jit
def kerb_start(d0, k, c, gap, side):
    return 0.0


@jit
def cubic_force(d0, d1, pre, k, k3, c):
    """Discrete gradient of V = k d^2 / 2 + k3 d^4 / 4: exact, no division."""
    s2 = d0 * d0 + d0 * d1 + d1 * d1
    f = k * 0.5 * (d0 + d1) + k3 * 0.25 * (d0 + d1) * (d0 * d0 + d1 * d1)
    return f, 0.5 * k + k3 * 0.25 * (s2 + d1 * (d0 + 2.0 * d1)), c, False


@jit
def cubic_linear(d0, d1, nu1, pre, k, k3, c):
    return False, 0.0, 0.0  # never on a linear piece (unless k3 = 0, not worth a case)


@jit
def kerb_force(d0, d1, pre, k, c, gap, side):
    """Discrete gradient of the contact's spring; its damper for the part of the step in
    contact, and only if the step closes the contact (side * (d1 - d0) > 0)."""
    o0 = side * d0 - gap
    o1 = side * d1 - gap
    closing = side * (d1 - d0) > 0.0
    if o0 > 0.0 and o1 > 0.0:
        frac = 1.0
        f = side * k * 0.5 * (o0 + o1)
        kel = 0.5 * k
    elif o0 <= 0.0 and o1 <= 0.0:
        return 0.0, 0.0, 0.0, True
    else:
        dd = d1 - d0
        f = (kerb_energy(d1, k, gap, side) - kerb_energy(d0, k, gap, side)) / dd
        t1 = side * k * o1 if o1 > 0.0 else 0.0
        kel = (t1 - f) / dd
        frac = max(o0, o1) / abs(o1 - o0)
    return f, kel, (c * frac if closing else 0.0), o0 > 0.0 and o1 > 0.0


@jit
def kerb_linear(d0, d1, nu1, pre, k, c, gap, side):
    o0 = side * d0 - gap
    o1 = side * d1 - gap
    if (o0 > 0.0) != (o1 > 0.0):
        return False, 0.0, 0.0
    if o1 <= 0.0:
        return True, 0.0, 0.0
    closing = side * (d1 - d0) > 0.0
    if closing != (side * nu1 > 0.0):  # the damper would switch within the step
        return False, 0.0, 0.0
    ca = c if closing else 0.0
    return True, side * k * o1 + ca * nu1, ca


# -- the coupling laws as data ------------------------------------------------------------------
@dataclass(frozen=True)
class CouplingLaw:
    """What the integrators and the linear model need of a coupling law.

    ``params``: the element's numbers the compiled functions take, in order, by name (the
    element's ``values``); ``table``: the law reads a piecewise-linear table (its
    ``stop`` parameter: the stiffness beyond it) of the element. The compiled functions,
    by name in this module: ``torque(d, dv, *params) -> (T, damper power)`` (with a table:
    ``torque(dv, spring, *params)``, the spring torque looked up by the integrator), and
    the fast integrator's ``start``, ``force`` and ``linear`` (see the section above).
    ``stiffness``: the linearised stiffness of the linear model (lash taken up);
    ``energy``: the elastic energy at a deflection (energy balance, plain Python);
    ``reference``: the plain-numpy torque the independent solve_ivp path uses.
    """

    name: str
    params: tuple[str, ...]
    torque: str
    start: str
    force: str
    linear: str
    stiffness: Callable[[dict], float]
    energy: Callable[[float, dict], float]
    reference: Callable[[float, float, dict], float]
    table: bool = False


def _lash_energy(d: float, v: dict) -> float:
    over = abs(d) - v["half_backlash_rad"]
    return 0.5 * v["stiffness_nm_per_rad"] * over * over if over > 0 else 0.0


def _lash_reference(d, dv, v: dict):
    """Elementwise over numpy arrays (d, dv and the values stacked for several elements)."""
    over = np.abs(d) - v["half_backlash_rad"]
    contact = over > 0
    spring = np.where(contact, v["stiffness_nm_per_rad"] * np.sign(d) * over, 0.0)
    return spring + np.where(contact, v["damping_nm_s_per_rad"] * dv, 0.0)


def _table_energy(d: float, v: dict) -> float:
    """Integral of the characteristic from 0 to d, exact (trapezoids between the
    breakpoints of a piecewise-linear curve; the stop stiffness beyond its ends)."""
    xs, ts = v["table"]
    k_stop = v["stop_stiffness_nm_per_rad"]
    lo, hi = min(0.0, d), max(0.0, d)
    grid = np.concatenate(([lo], xs[(xs > lo) & (xs < hi)], [hi]))
    tq = np.interp(grid, xs, ts)
    tq = np.where(grid > xs[-1], ts[-1] + k_stop * (grid - xs[-1]), tq)
    tq = np.where(grid < xs[0], ts[0] + k_stop * (grid - xs[0]), tq)
    work = float(np.trapezoid(tq, grid))
    return work if d >= 0.0 else -work


def _table_reference(d: float, dv: float, v: dict) -> float:
    xs, ts = v["table"]
    if xs[0] <= d <= xs[-1]:
        spring = float(np.interp(d, xs, ts))
    else:
        end = -1 if d > xs[-1] else 0
        spring = ts[end] + v["stop_stiffness_nm_per_rad"] * (d - xs[end])
    return spring + v["damping_nm_s_per_rad"] * dv


def _kerb_energy(d: float, v: dict) -> float:
    over = v["side"] * d - v["gap_rad"]
    return 0.5 * v["stiffness_nm_per_rad"] * over * over if over > 0 else 0.0


def _kerb_reference(d, dv, v: dict):
    """Elementwise over numpy arrays, as _lash_reference."""
    side = v["side"]
    over = side * d - v["gap_rad"]
    closing = np.maximum(side * dv, 0.0)
    return np.where(over > 0, side * (v["stiffness_nm_per_rad"] * over + v["damping_nm_s_per_rad"] * closing), 0.0)


COUPLING_LAWS = {
    # spring-damper with a dead band (meshes, splines, dog clutch; shafts and tyres with none)
    "lash": CouplingLaw(
        "lash", ("stiffness_nm_per_rad", "damping_nm_s_per_rad", "half_backlash_rad"),
        "lash", "lash_start", "lash_force", "lash_linear",
        stiffness=lambda v: v["stiffness_nm_per_rad"], energy=_lash_energy, reference=_lash_reference),
    # multi-stage damper springs: a piecewise-linear table ending on stops, and a damper
    "table": CouplingLaw(
        "table", ("damping_nm_s_per_rad",), "table_damper", "table_start", "table_force", "table_linear",
        stiffness=lambda v: v["linear_stiffness_nm_per_rad"], energy=_table_energy, reference=_table_reference,
        table=True),
    # linear + cubic spring and a damper (a nonlinear energy sink's spring)
    "cubic": CouplingLaw(
        "cubic", ("stiffness_nm_per_rad", "cubic_stiffness_nm_per_rad3", "damping_nm_s_per_rad"),
        "cubic", "cubic_start", "cubic_force", "cubic_linear",
        stiffness=lambda v: v["stiffness_nm_per_rad"],
        energy=lambda d, v: 0.5 * v["stiffness_nm_per_rad"] * d * d + 0.25 * v["cubic_stiffness_nm_per_rad3"] * d ** 4,
        reference=lambda d, dv, v: (v["stiffness_nm_per_rad"] * d + v["cubic_stiffness_nm_per_rad3"] * d ** 3
                                    + v["damping_nm_s_per_rad"] * dv)),
    # a contact that only pushes, against the ground (the impact scenarios' kerb): free at
    # the linearisation point, so no stiffness in the linear model
    "kerb": CouplingLaw(
        "kerb", ("stiffness_nm_per_rad", "damping_nm_s_per_rad", "gap_rad", "side"),
        "kerb", "kerb_start", "kerb_force", "kerb_linear",
        stiffness=lambda v: 0.0, energy=_kerb_energy, reference=_kerb_reference),
}
