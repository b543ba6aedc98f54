"""The fast integrator: an energy-consistent implicit step of the same equations.

Why not just a bigger RK4 step (docs/performance.md): explicit RK4 is stability-limited
near 60 us by the stiffest eigenvalues of the driveline, the inboard joints J8 relaxing
through their shaft and spline dampers (-4.6e4 1/s) and the undamped 3.6 kHz first-gear
mesh; and a generic implicit method is defeated by the lash zones, which open and close
thousands of times in a snap-start. This step is built for that structure:

* angles by the trapezoidal rule, ``phi1 = phi0 + h (w0 + w1) / 2``;
* every spring (dead bands, damper stages and stop, shafts, tyres) by its discrete
  gradient ``F = (V(d1) - V(d0)) / (d1 - d0)``: the elastic work over the step equals the
  change of spring energy exactly, whether or not a lash zone opens or closes inside
  the step, so no contact can create energy;
* every damper at ``theta * w1 + (1 - theta) * w0`` of its relative speed, acting for the
  fraction of the step its lash zone is in contact;
* engine (with its governors), the clutch law and road loads at the step's midpoint;
* a stuck clutch as one body J1 + J2 whose internal torque must stay within the static
  capacity (breakaway otherwise); a lock-up when the slip would change sign in a step;
* the end speeds solved by Newton's method on the tree-structured driveline (chain
  J2..J7, two wheel branches): the linear system is eliminated from the leaves to the
  differential in O(n), no matrix is formed.

Work and losses are booked with the very forces of the step, so the discrete energy
balance (engine work = kinetic + elastic energy + losses) holds to the Newton tolerance.
Same state vector, parameter vector, record and peak bookkeeping as :mod:`kernel`, whose
physics functions (engine map, governor, clutch law, road load, damper table) it calls.
"""
from __future__ import annotations

from numba import njit
import numpy as np

from . import kernel as K
from .layout import DIFF, ELEMENTS, ENGINE, N_DOF, N_ELEM, PLATE

# -- the tree the elimination walks: each non-root node with the element to its parent --
def _tree() -> tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]]:
    """Leaf-to-root elimination order from the element topology (root: the differential)."""
    adj: dict[int, list[tuple[int, int]]] = {}
    for e, el in enumerate(ELEMENTS):
        adj.setdefault(el.a, []).append((el.b, e))
        adj.setdefault(el.b, []).append((el.a, e))
    order, parent, elem = [], [], []
    seen = {DIFF}
    stack = [(DIFF, -1, -1)]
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
            elem.append(e)
    return tuple(order), tuple(parent), tuple(elem)


ORDER, PARENT, VIA = _tree()
ROOT = DIFF
N_TREE = len(ORDER)
assert ENGINE not in ORDER and len(ORDER) == N_DOF - 2  # J1 hangs on the clutch, J7 is the root

EA = K.EA
EB = K.EB
MAX_NEWTON = 12
E_TOL = 1e-7  # Newton tolerance: work of the residual torques over one step [J] (<< 1e-4 of a run's engine work)
DEFAULT_THETA = 0.5
DEFAULT_ATOL_NM = 5.0  # error control: local error of the half-shaft and tyre torques [N m] ...
DEFAULT_RTOL = 1e-3  # ... plus this fraction of the element's spring torque
# work counters (the ``stats`` array): sub-steps taken, Newton passes, sub-steps rejected
ST_SUBSTEPS, ST_NEWTON, ST_REJECTED = range(3)
N_STATS = 3


@njit(cache=True, error_model="numpy", _nrt=False)
def _lash_energy(d, k, bl):
    if d > bl:
        o = d - bl
    elif d < -bl:
        o = d + bl
    else:
        return 0.0
    return 0.5 * k * o * o


@njit(cache=True, error_model="numpy", _nrt=False)
def _region(d, bl):
    """0: contact on the coast side, 1: inside the dead band, 2: contact on the drive side."""
    return 0 if d < -bl else (1 if d <= bl else 2)


@njit(cache=True, error_model="numpy", _nrt=False)
def _lash_secant(d0, d1, k, bl):
    """Discrete-gradient spring torque of a dead-band element and its d/d(d1)."""
    r0 = _region(d0, bl)
    r1 = _region(d1, bl)
    if r0 == r1:  # one linear piece: the secant is the torque at the mean deflection
        if r0 == 1:
            return 0.0, 0.0
        dm = 0.5 * (d0 + d1)
        return k * (dm - bl if r0 == 2 else dm + bl), 0.5 * k
    dd = d1 - d0
    f = (_lash_energy(d1, k, bl) - _lash_energy(d0, k, bl)) / dd
    t1 = k * (d1 - bl) if r1 == 2 else (k * (d1 + bl) if r1 == 0 else 0.0)
    return f, (t1 - f) / dd


@njit(cache=True, error_model="numpy", _nrt=False)
def _damper_segment(d, p):
    """Index of the damper-table piece holding d (0 and n = the stops), and its slope."""
    o = K.P_TABLES
    n = int(p[K.SC_N_DMP])
    if d <= p[o]:
        return 0, p[K.SC_DMP_KSTOP]
    if d >= p[o + n - 1]:
        return n, p[K.SC_DMP_KSTOP]
    i = 1
    while p[o + i] < d:
        i += 1
    return i, (p[o + n + i] - p[o + n + i - 1]) / (p[o + i] - p[o + i - 1])


@njit(cache=True, error_model="numpy", _nrt=False)
def _damper_piece_bounds(seg, p):
    """Deflection range of the damper-table piece ``seg`` (see _damper_segment)."""
    o = K.P_TABLES
    n = int(p[K.SC_N_DMP])
    lo = -np.inf if seg == 0 else p[o + seg - 1]
    hi = np.inf if seg == n else p[o + seg]
    return lo, hi


@njit(cache=True, error_model="numpy", _nrt=False)
def _damper_work(d0, d1, p):
    """Integral of the damper characteristic from d0 to d1 (exact: piecewise linear)."""
    o = K.P_TABLES
    n = int(p[K.SC_N_DMP])
    lo, hi, sign = d0, d1, 1.0
    if d1 < d0:
        lo, hi, sign = d1, d0, -1.0
    total = 0.0
    a = lo
    ta = K.damper_torque(a, p)
    for i in range(n + 1):  # walk the breakpoints between lo and hi
        b = hi if i == n else min(max(p[o + i], lo), hi)
        if b > a:
            tb = K.damper_torque(b, p)
            total += 0.5 * (ta + tb) * (b - a)
            a, ta = b, tb
    return sign * total


@njit(cache=True, error_model="numpy", _nrt=False)
def _damper_secant(d0, d1, p):
    s0, k0 = _damper_segment(d0, p)
    s1, k1 = _damper_segment(d1, p)
    if s0 == s1:
        return K.damper_torque(0.5 * (d0 + d1), p), 0.5 * k0
    dd = d1 - d0
    f = _damper_work(d0, d1, p) / dd
    return f, (K.damper_torque(d1, p) - f) / dd


@njit(cache=True, error_model="numpy", _nrt=False)
def _contact_fraction(d0, d1, bl):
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


@njit(cache=True, error_model="numpy", _nrt=False)
def _net_engine_side(w1m, w2m, gi0, h, gov_on, throttle, clamp_n, stuck, slip_dir, p):
    """Engine torque on J1, clutch torque (0 when stuck), driver torque and governor integral
    at the end of the step, for midpoint speeds w1m, w2m."""
    gi1 = gi0 + h * p[K.SC_GOV_KI] * (p[K.SC_GOV_W] - w1m) if gov_on else gi0
    t_eng, u, u_gov, t_drv = K.engine_torque(w1m, throttle, 0.5 * (gi0 + gi1), p)
    t_cl = 0.0
    if not stuck:
        slip_m = w1m - w2m
        cap_k = p[K.SC_FACES_R] * K.kinetic_mu(slip_m, p) * clamp_n
        t_cl = K.slip_torque(slip_m if slip_dir == 0.0 else slip_dir, cap_k, t_drv, p)
    return t_eng, t_cl, gi1


@njit(cache=True, error_model="numpy", _nrt=False)
def _slopes(x, h, throttle, clamp_n, stuck, p, slopes):
    """d/dw of the net torque on J1 (engine - clutch) and of the two road loads, at the
    state x: Newton's slopes for the externals. Any value gives a correct step (the
    forces booked are those Newton used); a good one saves passes."""
    w1 = x[K.X_W + ENGINE]
    w2 = x[K.X_W + PLATE]
    gi0 = x[K.X_GOV]
    gov_on = K.governor_integrates(w1, gi0, throttle, K.governor_demand(w1, gi0, p), p)
    te0, tc0, _ = _net_engine_side(w1, w2, gi0, h, gov_on, throttle, clamp_n, stuck, 0.0, p)
    eps = 1e-6 * (1.0 + abs(w1))
    te_e, tc_e, _ = _net_engine_side(w1 + eps, w2, gi0, h, gov_on, throttle, clamp_n, stuck, 0.0, p)
    slopes[0] = ((te_e - tc_e) - (te0 - tc0)) / eps
    for n in range(2):
        w = x[K.X_W + N_DOF - 2 + n]
        eps = 1e-6 * (1.0 + abs(w))
        slopes[1 + n] = 0.5 * (K._road_torque(w + eps, p) - K._road_torque(w - eps, p)) / eps


@njit(cache=True, error_model="numpy", _nrt=False)
def _solve_step(x, xn, h, clamp_n, throttle, p, theta, stuck, v1, d0, nu0, mh, slopes, diag, off, rhs,
                delta, elem_t, stats, slip_dir=0.0):
    """Newton iteration for one step. Returns (status, clutch torque).

    status 0: converged (xn holds the new state with energies booked, elem_t the element
    torques at the end); 1: Newton did not converge (xn untouched); 2: the stuck clutch
    would need more than its static capacity (breakaway; xn untouched).
    On entry ``v1`` holds the initial guess of the end speeds, ``d0``/``nu0`` each element's
    deflection and relative speed at the start, ``mh`` each inertia over h, ``slopes`` the
    Newton slopes of the net J1 torque and the two road loads (see _slopes). ``slip_dir``
    (+-1) fixes the direction of slip for a breakaway step, which starts from zero slip.

    Each pass evaluates every force at the current end speeds; when the work the residual
    would do over the step is below E_TOL the step is taken with exactly those forces
    (so the energy booked is the energy moved), otherwise one Newton update follows.
    """
    ij = K.P_INVJ
    cap_s = p[K.SC_FACES_R] * p[K.SC_MU_S] * clamp_n
    gi0 = x[K.X_GOV]
    # the governor's integrate/hold switch is decided at the start of the step: a switch
    # that flips with the iterate would keep Newton from converging
    gov_on = K.governor_integrates(x[K.X_W + ENGINE], gi0, throttle, K.governor_demand(x[K.X_W + ENGINE], gi0, p), p)
    w1_0 = x[K.X_W + ENGINE]
    w2_0 = x[K.X_W + PLATE]
    wl_0 = x[K.X_W + N_DOF - 2]
    wr_0 = x[K.X_W + N_DOF - 1]
    t_eng = 0.0
    t_cl = 0.0
    gi1 = gi0
    t_rdl = 0.0
    t_rdr = 0.0
    damp_work = 0.0
    have_end = False  # end torques and damper work already taken (linear update)
    slope_e = slopes[0]
    slope_l = slopes[1]
    slope_r = slopes[2]
    # the damper's piece at the start: most steps stay on it (no table search per pass)
    seg0, kseg0 = _damper_segment(d0[0], p)
    lo0, hi0 = _damper_piece_bounds(seg0, p)
    t_d0 = K.damper_torque(d0[0], p)
    converged = False
    for it in range(MAX_NEWTON):
        stats[ST_NEWTON] += 1.0
        if stuck:
            v1[ENGINE] = v1[PLATE]
        w1m = 0.5 * (w1_0 + v1[ENGINE])
        w2m = 0.5 * (w2_0 + v1[PLATE])
        t_eng, t_cl, gi1 = _net_engine_side(w1m, w2m, gi0, h, gov_on, throttle, clamp_n, stuck, slip_dir, p)
        wlm = 0.5 * (wl_0 + v1[N_DOF - 2])
        wrm = 0.5 * (wr_0 + v1[N_DOF - 1])
        t_rdl = K._road_torque(wlm, p)
        t_rdr = K._road_torque(wrm, p)
        # residual: forces - M (v1 - v0) / h, with every force at the current end speeds
        for i in range(N_DOF):
            diag[i] = mh[i]
            rhs[i] = -(v1[i] - x[K.X_W + i]) * mh[i]
        rhs[ENGINE] += t_eng - t_cl
        rhs[PLATE] += t_cl
        rhs[N_DOF - 2] -= t_rdl
        rhs[N_DOF - 1] -= t_rdr
        damp_work = 0.0
        linear = slip_dir != 0.0 or stuck or (w1m - w2m) * (w1_0 - w2_0) > 0.0
        for e in range(N_ELEM):
            a = EA[e]
            b = EB[e]
            r = p[K.P_ER + e]
            nu1 = v1[a] - r * v1[b]
            d1 = d0[e] + 0.5 * h * (nu0[e] + nu1)
            if e == 0:
                c = p[K.P_EC]
                if lo0 <= d1 <= hi0:  # still on the start piece: the secant is the mean torque
                    fel = t_d0 + 0.5 * kseg0 * (d1 - d0[0])
                    kel = 0.5 * kseg0
                else:
                    fel, kel = _damper_secant(d0[e], d1, p)
                    linear = False
            else:
                bl = p[K.P_EBL + e]
                fel, kel = _lash_secant(d0[e], d1, p[K.P_EK + e], bl)
                c = p[K.P_EC + e] * _contact_fraction(d0[e], d1, bl)
                if bl > 0.0 and _region(d0[e], bl) != _region(d1, bl):
                    linear = False
            fd = c * (theta * nu1 + (1.0 - theta) * nu0[e])
            damp_work += fd * 0.5 * (nu0[e] + nu1)
            fe = fel + fd
            kap = kel * 0.5 * h + c * theta
            rhs[a] -= fe
            rhs[b] += r * fe
            diag[a] += kap
            diag[b] += kap * r * r
            off[e] = -kap * r
        if stuck:  # J1 and J2 as one body: merge the engine's equation into the plate's
            diag[PLATE] += diag[ENGINE]
            rhs[PLATE] += rhs[ENGINE]
            rhs[ENGINE] = 0.0
        # converged when the residual torques would do negligible work over the step, at
        # the mean speed and at the speed change they would cause (so also at rest)
        work = 0.0
        for i in range(N_DOF):
            work += abs(rhs[i]) * (0.5 * abs(x[K.X_W + i] + v1[i]) + abs(rhs[i]) / mh[i])
        work *= h
        if not np.isfinite(work):
            return 1, 0.0
        if work < E_TOL:
            converged = True
            break
        # one Newton update; the slopes of the engine side and the road loads join the diagonal
        diag[PLATE if stuck else ENGINE] -= 0.5 * slope_e
        diag[N_DOF - 2] += 0.5 * slope_l
        diag[N_DOF - 1] += 0.5 * slope_r
        # tree elimination, leaves first, then back-substitution from the differential
        for n in range(N_TREE):
            i = ORDER[n]
            q = PARENT[n]
            inv = 1.0 / diag[i]
            diag[i] = inv  # kept inverted for the back-substitution
            g = off[VIA[n]] * inv
            diag[q] -= g * off[VIA[n]]
            rhs[q] -= g * rhs[i]
        delta[ROOT] = rhs[ROOT] / diag[ROOT]
        for n in range(N_TREE - 1, -1, -1):
            i = ORDER[n]
            delta[i] = (rhs[i] - off[VIA[n]] * delta[PARENT[n]]) * diag[i]
        delta[ENGINE] = delta[PLATE] if stuck else rhs[ENGINE] / diag[ENGINE]
        for i in range(N_DOF):
            v1[i] += delta[i]
        if linear:
            # every element stayed on one linear piece: if the update keeps them there, the
            # forces are affine in v1 and the update solved the step exactly, the engine side
            # and road loads to their slopes. Take it, booked with those linearised forces.
            # (the same loop prepares the end torques and the damper work, used if it holds)
            damp_work = 0.0
            for e in range(N_ELEM):
                a = EA[e]
                b = EB[e]
                r = p[K.P_ER + e]
                nu1 = v1[a] - r * v1[b]
                d1 = d0[e] + 0.5 * h * (nu0[e] + nu1)
                if e == 0:
                    if not lo0 <= d1 <= hi0:
                        linear = False
                        break
                    c = p[K.P_EC]
                    elem_t[e] = t_d0 + kseg0 * (d1 - d0[0]) + c * nu1
                else:
                    bl = p[K.P_EBL + e]
                    reg = _region(d1, bl)
                    if bl > 0.0 and _region(d0[e], bl) != reg:
                        linear = False
                        break
                    if reg == 1 and bl > 0.0:
                        c = 0.0
                        elem_t[e] = 0.0
                    else:
                        c = p[K.P_EC + e]
                        elem_t[e] = p[K.P_EK + e] * (d1 - bl if reg == 2 else d1 + bl) + c * nu1
                damp_work += c * (theta * nu1 + (1.0 - theta) * nu0[e]) * 0.5 * (nu0[e] + nu1)
            w1n = 0.5 * (w1_0 + v1[ENGINE])
            if slip_dir == 0.0 and not stuck and (w1n - 0.5 * (w2_0 + v1[PLATE])) * (w1_0 - w2_0) <= 0.0:
                linear = False
            if linear:
                t_eng += 0.5 * slope_e * delta[PLATE if stuck else ENGINE]
                t_rdl += 0.5 * slope_l * delta[N_DOF - 2]
                t_rdr += 0.5 * slope_r * delta[N_DOF - 1]
                if gov_on:
                    gi1 = gi0 + h * p[K.SC_GOV_KI] * (p[K.SC_GOV_W] - w1n)
                have_end = True
                converged = True
                break
    if not converged:
        return 1, 0.0
    if stuck:
        # the internal torque that keeps the engine with the plate, from J1's own equation
        t_cl = t_eng - (v1[ENGINE] - w1_0) * mh[ENGINE]
        if abs(t_cl) > cap_s:
            return 2, t_cl
    if not have_end:  # the element torques at the end (the RK4 kernel's definition)
        for e in range(N_ELEM):
            a = EA[e]
            b = EB[e]
            r = p[K.P_ER + e]
            nu1 = v1[a] - r * v1[b]
            d1 = d0[e] + 0.5 * h * (nu0[e] + nu1)
            if e == 0:
                elem_t[e] = K.damper_torque(d1, p) + p[K.P_EC] * nu1
            else:
                elem_t[e], _ = K._coupling(d1, nu1, p[K.P_EK + e], p[K.P_EC + e], p[K.P_EBL + e])
    # the new state; work and losses booked with the forces of the step
    for i in range(N_DOF):
        xn[K.X_PHI + i] = x[K.X_PHI + i] + 0.5 * h * (x[K.X_W + i] + v1[i])
        xn[K.X_W + i] = v1[i]
    xn[K.X_GOV] = gi1
    w1m = 0.5 * (w1_0 + v1[ENGINE])
    w2m = 0.5 * (w2_0 + v1[PLATE])
    xn[K.X_EN + 0] = x[K.X_EN + 0] + h * t_eng * w1m
    xn[K.X_EN + 1] = x[K.X_EN + 1] + h * t_cl * (w1m - w2m)
    xn[K.X_EN + 2] = x[K.X_EN + 2] + h * damp_work
    xn[K.X_EN + 3] = x[K.X_EN + 3] + h * (t_rdl * 0.5 * (wl_0 + v1[N_DOF - 2]) + t_rdr * 0.5 * (wr_0 + v1[N_DOF - 1]))
    for i in range(K.X_EN + 4, xn.shape[0]):
        xn[i] = x[i]
    return 0, t_cl


@njit(cache=True, error_model="numpy", _nrt=False)
def _clamp_at(F0, target, rate, tau):
    return F0 + min(max(target - F0, -rate * tau), rate * tau)


# -- adaptive sub-steps -------------------------------------------------------------------
# The caller's step h is a macro step on the output grid. Inside it the integrator takes
# sub-steps whose size follows a local error estimate (Milne's device: the corrector
# against a quadratic extrapolation of the previous sub-steps' mean accelerations),
# measured where the engineer reads the result: the torque of the half-shafts and tyres.
# Lash rattle in the small gearbox inertias therefore does not drive the step size.
H_A1 = 0  # hist layout: mean accelerations of the last sub-step [N_DOF]
H_A2 = N_DOF  # ... of the one before [N_DOF]
H_H1 = 2 * N_DOF  # their sub-step sizes [s]
H_H2 = H_H1 + 1
H_VALID = H_H2 + 1  # how many of the two are valid (0..2)
H_NEXT = H_VALID + 1  # sub-step size the error control suggests next [s] (0 = the macro step)
H_SLOPES = H_NEXT + 1  # Newton slopes of the externals (see _slopes) [3] ...
H_SLOPE_AGE = H_SLOPES + 3  # ... macro steps since they were taken (-1 = never)
H_SLOPE_STUCK = H_SLOPE_AGE + 1  # ... and the clutch state they were taken in
N_HIST = H_SLOPE_STUCK + 1
SLOPE_EVERY = 16  # macro steps between fresh slopes (a stale slope only costs Newton passes)
H_MIN_S = 2e-6  # smallest sub-step [s]
ERR_ELEMENTS = (7, 8, 9, 10)  # half-shafts and tyres, LH and RH (layout.ELEMENTS order)


def new_hist() -> np.ndarray:
    """The error-control state of a fresh run."""
    hist = np.zeros(N_HIST)
    hist[H_SLOPE_AGE] = -1.0
    return hist


@njit(cache=True, error_model="numpy", _nrt=False)
def _predict_all(hist, hs, pred):
    """Mean acceleration of every inertia over the coming sub-step of size hs, extrapolated
    (quadratically from the last two sub-steps once there are two)."""
    n = hist[H_VALID]
    if n < 1.0:
        for i in range(N_DOF):
            pred[i] = 0.0
        return
    f = 0.0 if n < 2.0 else (hist[H_H1] + hs) / (hist[H_H1] + hist[H_H2])
    for i in range(N_DOF):
        a1 = hist[H_A1 + i]
        pred[i] = a1 + (a1 - hist[H_A2 + i]) * f


@njit(cache=True, error_model="numpy", _nrt=False)
def _error_ratio(x, xn, hist, hs, p, pred, atol_nm, rtol):
    """Estimated local error of a sub-step over its tolerance (> 1: too big); 0 without history."""
    if hist[H_VALID] < 2.0:
        return 0.0
    worst = 0.0
    for n in range(len(ERR_ELEMENTS)):
        e = ERR_ELEMENTS[n]
        a = EA[e]
        b = EB[e]
        r = p[K.P_ER + e]
        # speed discrepancy corrector - predictor at both ends of the element
        da = (xn[K.X_W + a] - x[K.X_W + a]) - hs * pred[a]
        db = (xn[K.X_W + b] - x[K.X_W + b]) - hs * pred[b]
        dnu = da - r * db
        err = abs(p[K.P_EK + e] * 0.5 * hs * dnu + p[K.P_EC + e] * dnu)
        d1 = xn[K.X_PHI + a] - r * xn[K.X_PHI + b]
        tol = atol_nm + rtol * abs(p[K.P_EK + e] * d1)
        if err > worst * tol:
            worst = err / tol
    return worst


@njit(cache=True, error_model="numpy", _nrt=False)
def _macro_step(x, xn, h, F0, target, rate, throttle, p, theta, t0, z, peaks, hist, atol_nm, rtol,
                aux, v1, d0, nu0, jv, mh, pred, slopes, diag, off, rhs, delta, elem_t, stats):
    """Advance x by the macro step h in error-controlled sub-steps; peaks and lock-up
    bookkeeping at the end of every sub-step. Returns False if a sub-step could not be
    solved even at the smallest size."""
    nx = x.shape[0]
    t = 0.0
    hs = hist[H_NEXT] if hist[H_NEXT] > 0.0 else h
    F = F0
    stuck = z[K.Z_STUCK] > 0.5
    age = hist[H_SLOPE_AGE]
    if age < 0.0 or age >= SLOPE_EVERY or (hist[H_SLOPE_STUCK] > 0.5) != stuck or hist[H_VALID] < 1.0:
        _slopes(x, h, throttle, _clamp_at(F0, target, rate, 0.5 * h), stuck, p, slopes)
        for i in range(3):
            hist[H_SLOPES + i] = slopes[i]
        hist[H_SLOPE_AGE] = 0.0
        hist[H_SLOPE_STUCK] = 1.0 if stuck else 0.0
    else:
        for i in range(3):
            slopes[i] = hist[H_SLOPES + i]
        hist[H_SLOPE_AGE] = age + 1.0
    while t < h * (1.0 - 1e-9):
        left = h - t
        if hs >= left * 0.999 or left - hs < 0.1 * hs:
            hs_try = left  # land on the macro grid
        else:
            hs_try = hs
        inv_h = 1.0 / hs_try
        for i in range(N_DOF):
            mh[i] = inv_h * jv[i]
        Fm = _clamp_at(F, target, rate, 0.5 * hs_try)
        for e in range(N_ELEM):
            a = EA[e]
            b = EB[e]
            r = p[K.P_ER + e]
            d0[e] = x[K.X_PHI + a] - r * x[K.X_PHI + b]
            nu0[e] = x[K.X_W + a] - r * x[K.X_W + b]
        _predict_all(hist, hs_try, pred)
        for i in range(N_DOF):  # Newton's first guess: the extrapolated acceleration
            v1[i] = x[K.X_W + i] + hs_try * pred[i]
        now_stuck = stuck
        status, t_cl = _solve_step(x, xn, hs_try, Fm, throttle, p, theta, now_stuck, v1, d0, nu0, mh, slopes,
                                   diag, off, rhs, delta, elem_t, stats)
        if status == 2:  # breakaway: slip from here, in the direction the torque pushes
            now_stuck = False
            for i in range(N_DOF):
                v1[i] = x[K.X_W + i]
            status, t_cl = _solve_step(x, xn, hs_try, Fm, throttle, p, theta, now_stuck, v1, d0, nu0, mh, slopes,
                                       diag, off, rhs, delta, elem_t, stats, 1.0 if t_cl > 0.0 else -1.0)
        elif status == 0 and not now_stuck:
            slip0 = x[K.X_W + ENGINE] - x[K.X_W + PLATE]
            slip1 = xn[K.X_W + ENGINE] - xn[K.X_W + PLATE]
            if slip0 * slip1 <= 0.0 or abs(slip1) < p[K.SC_WINDOW]:
                # the plate reaches the flywheel inside the step: lock up if the static
                # capacity holds them together; else xn keeps the slip, now reversed
                for i in range(N_DOF):
                    v1[i] = xn[K.X_W + i]
                st2, t2 = _solve_step(x, xn, hs_try, Fm, throttle, p, theta, True, v1, d0, nu0, mh, slopes,
                                      diag, off, rhs, delta, elem_t, stats)
                if st2 == 0:
                    now_stuck = True
                    t_cl = t2
        if status != 0:
            if hs_try <= H_MIN_S:
                return False
            hs = max(0.25 * hs_try, H_MIN_S)  # Newton failed: a much smaller step
            stats[ST_REJECTED] += 1.0
            continue
        err = _error_ratio(x, xn, hist, hs_try, p, pred, atol_nm, rtol)
        if err > 1.0 and hs_try > H_MIN_S:
            hs = max(hs_try * max(0.2, 0.9 * err ** (-1.0 / 3.0)), H_MIN_S)
            stats[ST_REJECTED] += 1.0
            continue
        # accept the sub-step
        stats[ST_SUBSTEPS] += 1.0
        for i in range(N_DOF):
            hist[H_A2 + i] = hist[H_A1 + i]
            hist[H_A1 + i] = (xn[K.X_W + i] - x[K.X_W + i]) * inv_h
        hist[H_H2] = hist[H_H1]
        hist[H_H1] = hs_try
        hist[H_VALID] = min(hist[H_VALID] + 1.0, 2.0)
        for i in range(nx):
            x[i] = xn[i]
        t += hs_try
        F = _clamp_at(F0, target, rate, t)
        stuck = now_stuck
        aux[K.A_CLUTCH] = t_cl
        aux[K.A_STUCK] = 1.0 if stuck else 0.0
        K._bookkeeping(z, peaks, elem_t, aux, t0 + t)
        # next size: the error's cube-root law (second-order method), growth at most x2
        grow = 2.0 if err < 0.1 else 0.9 * err ** (-1.0 / 3.0)
        hs = min(max(hs_try, hs) * min(grow, 2.0), h)
    hist[H_NEXT] = hs
    return True


@njit(cache=True, error_model="numpy")
def advance(x, z, u, n_steps, step0, h, p, rec, rec_every, peaks, out_row, stats, hist,
            atol_nm=DEFAULT_ATOL_NM, rtol=DEFAULT_RTOL, theta=DEFAULT_THETA):
    """Advance ``n_steps`` macro steps of size ``h``; same contract as :func:`kernel.advance`
    (inputs held, records every ``rec_every`` macro steps, peaks at every sub-step,
    ``out_row`` = the final state). ``hist`` (:func:`new_hist` at the start of a run) carries
    the error control between calls; ``stats`` accumulates the work done (ST_* indices).
    Returns the number of macro steps taken (fewer only if the state diverged or a step
    could not be solved)."""
    nx = x.shape[0]
    k1 = np.empty(nx)
    xn = np.empty(nx)
    v1 = np.empty(N_DOF)
    d0 = np.empty(N_ELEM)
    nu0 = np.empty(N_ELEM)
    mh = np.empty(N_DOF)
    jv = np.empty(N_DOF)
    for i in range(N_DOF):
        jv[i] = 1.0 / p[K.P_INVJ + i]
    pred = np.empty(N_DOF)
    slopes = np.empty(3)
    diag = np.empty(N_DOF)
    off = np.empty(N_ELEM)
    rhs = np.empty(N_DOF)
    delta = np.empty(N_DOF)
    elem_t = np.empty(N_ELEM)
    aux = np.empty(K.N_AUX)
    sub_t = np.empty(N_ELEM)
    sub_aux = np.empty(K.N_AUX)

    throttle = min(max(u[K.U_THROTTLE], 0.0), 1.0)
    target = K.clamp_target_n(u[K.U_PEDAL], p)
    rate = p[K.SC_RATE]

    for s in range(n_steps):
        step = step0 + s
        t = step * h
        F = z[K.Z_CLAMP]
        if step == 0 or (rec_every > 0 and step % rec_every == 0 and int(z[K.Z_NREC]) < rec.shape[0]):
            # the state with the RK4 kernel's output definitions
            K.deriv(x, k1, F, throttle, p, elem_t, aux)
            if step == 0:
                K._bookkeeping(z, peaks, elem_t, aux, t)
            if rec_every > 0 and step % rec_every == 0 and int(z[K.Z_NREC]) < rec.shape[0]:
                row = int(z[K.Z_NREC])
                K._record(rec, row, t, x, k1, p, elem_t, aux)
                z[K.Z_NREC] = row + 1
        ok = _macro_step(x, xn, h, F, target, rate, throttle, p, theta, t, z, peaks, hist, atol_nm, rtol,
                         sub_aux, v1, d0, nu0, jv, mh, pred, slopes, diag, off, rhs, delta, sub_t, stats)
        z[K.Z_CLAMP] = _clamp_at(F, target, rate, h)
        total = 0.0
        for i in range(nx):
            total += x[i]
        if not ok or not np.isfinite(total):
            z[K.Z_DIVERGED] = 1.0
            return s + 1

    K.deriv(x, k1, z[K.Z_CLAMP], throttle, p, elem_t, aux)
    K._record(out_row, 0, (step0 + n_steps) * h, x, k1, p, elem_t, aux)
    return n_steps
