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
  capacity (breakaway otherwise; sub-steps shorten while that torque heads for the
  capacity, so a breakaway is found to 10 us); a lock-up when the slip would change sign
  in a step;
* the end speeds solved by Newton's method on the tree-structured driveline (chain
  J2..J7, two wheel branches): the linear system is eliminated from the leaves to the
  differential in O(n), no matrix is formed.

Work and losses are booked with the very forces of the step, so the discrete energy
balance (engine work = kinetic + elastic energy + losses) holds to the Newton tolerance.
Same state vector, parameter vector, record and peak bookkeeping as RK4 (:mod:`kernel`),
and the same laws (:mod:`laws`: engine map, governor, clutch law, road load, and each
coupling law's discrete-gradient form).

Written once for any driveline: :mod:`codegen` copies this file's functions into each
description's generated module, where the per-element terms (``couplings_*``), one Newton
pass (``newton_residual``: consecutive couplings of one law in one loop, the system in the
work array ``nw``; ``newton_update``: the tree elimination unrolled in local variables in the
description's leaf-to-root order), the special elements' helpers
(``engine_at``, ``road_at``, ...) and the layout's indices are generated, all inlined by numba
into the drivers below (docs/performance.md: what that is worth).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .laws import slip_torque
from .layout import U_PEDAL, U_THROTTLE, Z_CLAMP, Z_DIVERGED, Z_NREC, Z_STUCK

# Defined by each generated module, into which the functions below are copied:
N_DOF = N_X = N_CPL = N_AUX = ENGINE = PLATE = BELT_L = BELT_R = X_W = X_GOV = 0
X_EN_ENGINE = X_EN_SLIP = X_EN_ROAD = P_INVJ = P_CLUTCH_FACES_X_RADIUS_M = P_CLUTCH_MU_STATIC = 0
P_CLUTCH_MAX_CLAMP_LOAD_N = P_CLUTCH_RATE_N_PER_S = P_CLUTCH_STICK_WINDOW_RAD_S = N_OWN = A_CLUTCH = A_STUCK = 0
P_ENGINE_GOVERNOR_RAD_S = P_ENGINE_GOVERNOR_INTEGRAL_GAIN_PER_RAD = P_CLUTCH_SLIP_LAW = 0
NW_DELTA = N_NW = 0
ERR_CPL = ERR_A = ERR_B = ERR_R = ERR_K = ERR_C = ()
engine_at = governor_demand_at = governor_integrates_at = kinetic_mu_at = road_at = None
couplings_state = couplings_start = newton_residual = newton_update = couplings_linear = couplings_end = book_losses = None
deriv = record = bookkeeping = clamp_target_n = coupling_torques = record_picked = None

MAX_NEWTON = 12
E_TOL = 1e-7  # Newton tolerance: work of the residual torques over one step [J] (<< 1e-4 of a run's engine work)
DEFAULT_THETA = 0.5
DEFAULT_ATOL_NM = 5.0  # error control: local error of the half-shaft and tyre torques [N m] ...
DEFAULT_RTOL = 1e-3  # ... plus this fraction of the element's spring torque
# work counters (the ``stats`` array): sub-steps taken, Newton passes, sub-steps rejected
ST_SUBSTEPS = 0
ST_NEWTON = 1
ST_REJECTED = 2
ST_FAILED = 3  # why the last call stopped short: 0 it did not, FAIL_NEWTON, FAIL_BUDGET
N_STATS = 4
FAIL_NEWTON = 1.0  # no Newton solution even at the smallest sub-step
FAIL_BUDGET = 2.0  # more than MAX_ATTEMPTS tries of a sub-step in one macro step


@njit(cache=True, error_model="numpy", _nrt=False)
def _net_engine_side(w1m, w2m, gi0, h, gov_on, throttle, clamp_n, stuck, slip_dir, p, x):
    """Engine torque on J1, clutch torque (0 when stuck), driver torque and governor integral
    at the end of the step, for midpoint speeds w1m, w2m (x: the state at the start of the
    step, whose clutch temperature a thermal clutch's mu_k holds over the step)."""
    gi1 = gi0 + h * p[P_ENGINE_GOVERNOR_INTEGRAL_GAIN_PER_RAD] * (p[P_ENGINE_GOVERNOR_RAD_S] - w1m) if gov_on else gi0
    t_eng, u, u_gov, t_drv = engine_at(w1m, throttle, 0.5 * (gi0 + gi1), p)
    t_cl = 0.0
    if not stuck:
        slip_m = w1m - w2m
        cap_k = p[P_CLUTCH_FACES_X_RADIUS_M] * kinetic_mu_at(slip_m, p, x) * clamp_n
        t_cl = slip_torque(slip_m if slip_dir == 0.0 else slip_dir, cap_k, t_drv, p[P_CLUTCH_SLIP_LAW])
    return t_eng, t_cl, gi1


@njit(cache=True, error_model="numpy", _nrt=False)
def _slopes(x, h, throttle, clamp_n, stuck, p, slopes):
    """d/dw of the net torque on J1 (engine - clutch) and of the two road loads, at the
    state x: Newton's slopes for the externals. Any value gives a correct step (the
    forces booked are those Newton used); a good one saves passes."""
    w1 = x[X_W + ENGINE]
    w2 = x[X_W + PLATE]
    gi0 = x[X_GOV]
    gov_on = governor_integrates_at(w1, gi0, throttle, governor_demand_at(w1, gi0, p), p)
    te0, tc0, _ = _net_engine_side(w1, w2, gi0, h, gov_on, throttle, clamp_n, stuck, 0.0, p, x)
    eps = 1e-6 * (1.0 + abs(w1))
    te_e, tc_e, _ = _net_engine_side(w1 + eps, w2, gi0, h, gov_on, throttle, clamp_n, stuck, 0.0, p, x)
    slopes[0] = ((te_e - tc_e) - (te0 - tc0)) / eps
    for n in range(2):
        w = x[X_W + (BELT_L if n == 0 else BELT_R)]
        eps = 1e-6 * (1.0 + abs(w))
        slopes[1 + n] = 0.5 * (road_at(w + eps, p) - road_at(w - eps, p)) / eps


@njit(cache=True, error_model="numpy", _nrt=False)
def _solve_step(x, xn, h, clamp_n, throttle, p, theta, stuck, v1, d0, nu0, mh, slopes, nw, elem_t, stats,
                own_work, own_lin, slip_dir=0.0):
    """Newton iteration for one step. Returns (status, clutch torque).

    status 0: converged (xn holds the new state with energies booked, elem_t the element
    torques at the end); 1: Newton did not converge (xn untouched); 2: the stuck clutch
    would need more than its static capacity (breakaway; xn untouched).
    On entry ``v1`` holds the initial guess of the end speeds, ``d0``/``nu0`` each element's
    deflection and relative speed at the start, ``mh`` each inertia over h, ``slopes`` the
    Newton slopes of the net J1 torque and the two road loads (see _slopes); ``nw`` is scratch for
    the Newton system and its update (NW_* of the generated module). ``slip_dir``
    (+-1) fixes the direction of slip for a breakaway step, which starts from zero slip.
    ``own_work``/``own_lin``: scratch for the damper work of couplings booking their own loss.

    Each pass evaluates every force at the current end speeds; when the work the residual
    would do over the step is below E_TOL the step is taken with exactly those forces
    (so the energy booked is the energy moved), otherwise one Newton update follows.
    """
    cap_s = p[P_CLUTCH_FACES_X_RADIUS_M] * p[P_CLUTCH_MU_STATIC] * clamp_n
    gi0 = x[X_GOV]
    # the governor's integrate/hold switch is decided at the start of the step: a switch
    # that flips with the iterate would keep Newton from converging
    gov_on = governor_integrates_at(x[X_W + ENGINE], gi0, throttle, governor_demand_at(x[X_W + ENGINE], gi0, p), p)
    w1_0 = x[X_W + ENGINE]
    w2_0 = x[X_W + PLATE]
    wl_0 = x[X_W + BELT_L]
    wr_0 = x[X_W + BELT_R]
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
    # what each coupling keeps from the start of the step (e.g. the damper table's piece:
    # most steps stay on it, no table search per pass)
    pre = couplings_start(d0, p)
    converged = False
    it = 0
    for it in range(MAX_NEWTON):  # (the passes are counted once, after: no store per pass)
        if stuck:
            v1[ENGINE] = v1[PLATE]
        w1m = 0.5 * (w1_0 + v1[ENGINE])
        w2m = 0.5 * (w2_0 + v1[PLATE])
        t_eng, t_cl, gi1 = _net_engine_side(w1m, w2m, gi0, h, gov_on, throttle, clamp_n, stuck, slip_dir, p, x)
        wlm = 0.5 * (wl_0 + v1[BELT_L])
        wrm = 0.5 * (wr_0 + v1[BELT_R])
        t_rdl = road_at(wlm, p)
        t_rdr = road_at(wrm, p)
        linear = slip_dir != 0.0 or stuck or (w1m - w2m) * (w1_0 - w2_0) > 0.0
        # the residual (forces - M (v1 - v0) / h, every force at the current end speeds), each
        # coupling's discrete-gradient spring and damper with their Newton terms, and the work
        # the residual torques would do over the step
        work, damp_work, linear_c = newton_residual(x, v1, d0, nu0, pre, h, theta, p, mh, stuck,
                                                    t_eng, t_cl, t_rdl, t_rdr, own_work, nw)
        linear = linear and linear_c
        if not np.isfinite(work):
            stats[ST_NEWTON] += it + 1.0
            return 1, 0.0
        if work < E_TOL:  # negligible: the step is taken with exactly these forces
            converged = True
            break
        # one Newton update on the tree of the driveline (no matrix formed)
        newton_update(nw, stuck, slope_e, slope_l, slope_r, v1)
        if linear:
            # every coupling stayed on one linear piece: if the update keeps them there, the
            # forces are affine in v1 and the update solved the step exactly, the engine side
            # and road loads to their slopes. Take it, booked with those linearised forces.
            # (the same pass prepares the end torques and the damper work, used if it holds)
            linear, damp_lin = couplings_linear(v1, d0, nu0, pre, h, theta, p, elem_t, own_lin)
            w1n = 0.5 * (w1_0 + v1[ENGINE])
            if slip_dir == 0.0 and not stuck and (w1n - 0.5 * (w2_0 + v1[PLATE])) * (w1_0 - w2_0) <= 0.0:
                linear = False
            if linear:
                damp_work = damp_lin
                for i in range(own_work.shape[0]):
                    own_work[i] = own_lin[i]
                t_eng += 0.5 * slope_e * nw[NW_DELTA + (PLATE if stuck else ENGINE)]
                t_rdl += 0.5 * slope_l * nw[NW_DELTA + BELT_L]
                t_rdr += 0.5 * slope_r * nw[NW_DELTA + BELT_R]
                if gov_on:
                    gi1 = gi0 + h * p[P_ENGINE_GOVERNOR_INTEGRAL_GAIN_PER_RAD] * (p[P_ENGINE_GOVERNOR_RAD_S] - w1n)
                have_end = True
                converged = True
                break
    stats[ST_NEWTON] += it + 1.0
    if not converged:
        return 1, 0.0
    if stuck:
        # the internal torque that keeps the engine with the plate, from J1's own equation
        t_cl = t_eng - (v1[ENGINE] - w1_0) * mh[ENGINE]
        if abs(t_cl) > cap_s:
            return 2, t_cl
    if not have_end:  # the coupling torques at the end (the RK4 kernel's definition)
        couplings_end(v1, d0, nu0, h, p, elem_t)
    # the new state; work and losses booked with the forces of the step
    for i in range(2 * N_DOF, N_X):  # the states this step does not move keep their values
        xn[i] = x[i]
    for i in range(N_DOF):
        xn[i] = x[i] + 0.5 * h * (x[X_W + i] + v1[i])
        xn[X_W + i] = v1[i]
    xn[X_GOV] = gi1
    w1m = 0.5 * (w1_0 + v1[ENGINE])
    w2m = 0.5 * (w2_0 + v1[PLATE])
    xn[X_EN_ENGINE] = x[X_EN_ENGINE] + h * t_eng * w1m
    xn[X_EN_SLIP] = x[X_EN_SLIP] + h * t_cl * (w1m - w2m)
    book_losses(x, xn, h, damp_work, own_work, p)
    xn[X_EN_ROAD] = x[X_EN_ROAD] + h * (t_rdl * 0.5 * (wl_0 + v1[BELT_L]) + t_rdr * 0.5 * (wr_0 + v1[BELT_R]))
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
H_HOLD = H_SLOPE_STUCK + 1  # holding torque of a stuck clutch over the last sub-step [N m] ...
H_HOLD_OK = H_HOLD + 1  # ... 1 if that sub-step ended stuck (else H_HOLD means nothing)
N_HIST = H_HOLD_OK + 1
SLOPE_EVERY = 16  # macro steps between fresh slopes (a stale slope only costs Newton passes)
H_MIN_S = 2e-6  # smallest sub-step [s]
# A stuck clutch breaks loose where its holding torque reaches the static capacity, and a
# sub-step sees only that torque's mean over the sub-step: a sharp rise (a lash zone closing
# behind the plate) can cross the capacity and fall back inside one 0.5 ms sub-step that the
# half-shaft error control accepts. So a stuck sub-step may move the holding torque towards
# the capacity by at most the margin left (|T1| + |T1 - T0| <= capacity), down to sub-steps
# of H_HOLD_MIN_S, the RK4 reference's step: a breakaway is found to that time, as RK4 does.
H_HOLD_MIN_S = 1e-5
# tries of a sub-step (accepted or not) in one macro step before it counts as unsolvable:
# far more than landing at the smallest sub-step with every try rejected once needs
MAX_ATTEMPTS = 20000
# accepted sub-steps below H_MIN_S in one macro step (the error control shrinks them so only
# when it has collapsed; landing on the macro grid makes at most one): more is a failure
MAX_TINY = 200


def new_hist(n_dof: int) -> np.ndarray:
    """The error-control state of a fresh run (H_* above for a driveline of n_dof inertias)."""
    hist = np.zeros(2 * n_dof + 11)
    hist[2 * n_dof + 6] = -1.0  # H_SLOPE_AGE: never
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
    for n in range(len(ERR_CPL)):  # the couplings the description puts under error control
        a = ERR_A[n]
        b = ERR_B[n]
        r = p[ERR_R[n]]
        k = p[ERR_K[n]]
        # speed discrepancy corrector - predictor at both ends of the element
        da = (xn[X_W + a] - x[X_W + a]) - hs * pred[a]
        db = (xn[X_W + b] - x[X_W + b]) - hs * pred[b]
        dnu = da - r * db
        err = abs(k * 0.5 * hs * dnu + p[ERR_C[n]] * dnu)
        d1 = xn[a] - r * xn[b]
        tol = atol_nm + rtol * abs(k * d1)
        if err > worst * tol:
            worst = err / tol
    return worst


@njit(cache=True, error_model="numpy", _nrt=False)
def _macro_step(x, xn, h, F0, target, rate, throttle, p, theta, t0, z, peaks, hist, atol_nm, rtol,
                aux, v1, d0, nu0, jv, mh, pred, slopes, nw, elem_t, stats, own_work, own_lin):
    """Advance x by the macro step h in error-controlled sub-steps; peaks and lock-up
    bookkeeping at the end of every sub-step. Returns False if a sub-step could not be
    solved even at the smallest size."""
    nx = x.shape[0]
    t = 0.0
    hs = hist[H_NEXT] if hist[H_NEXT] > 0.0 else h
    F = F0
    stuck = z[Z_STUCK] > 0.5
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
    attempts = 0
    tiny = 0
    while t < h * (1.0 - 1e-9):
        attempts += 1
        if attempts > MAX_ATTEMPTS or tiny > MAX_TINY:  # sub-steps that neither land nor fail
            stats[ST_FAILED] = FAIL_BUDGET
            return False
        left = h - t
        if hs >= left * 0.999 or left - hs < 0.1 * hs:
            hs_try = left  # land on the macro grid
        else:
            hs_try = hs
        inv_h = 1.0 / hs_try
        for i in range(N_DOF):
            mh[i] = inv_h * jv[i]
        Fm = _clamp_at(F, target, rate, 0.5 * hs_try)
        couplings_state(x, p, d0, nu0)
        _predict_all(hist, hs_try, pred)
        for i in range(N_DOF):  # Newton's first guess: the extrapolated acceleration
            v1[i] = x[X_W + i] + hs_try * pred[i]
        now_stuck = stuck
        # the calls of _solve_step below pass the same argument types (stuck a run-time bool, slip_dir a
        # float): one compiled _solve_step, not one per constant (compile time)
        status, t_cl = _solve_step(x, xn, hs_try, Fm, throttle, p, theta, now_stuck, v1, d0, nu0, mh, slopes, nw, elem_t, stats, own_work, own_lin, 0.0)
        if stuck and status != 1 and hs_try > 1.1 * H_HOLD_MIN_S:
            # the holding torque against the capacity (H_HOLD_MIN_S above): breakaway, or
            # heading for it faster than the margin allows, inside a long sub-step: shorter
            # (a landing on the macro grid stretches a sub-step by up to 1.1: none is retried
            # once at H_HOLD_MIN_S, so the loop ends)
            cap_s = p[P_CLUTCH_FACES_X_RADIUS_M] * p[P_CLUTCH_MU_STATIC] * Fm
            rise = abs(t_cl - hist[H_HOLD])
            if hist[H_HOLD_OK] > 0.5 and abs(t_cl) + rise > cap_s:
                hs = max(hs_try * min(max(0.45 * (cap_s - abs(hist[H_HOLD])) / max(rise, 1e-9), 0.1), 0.5), H_HOLD_MIN_S)
                stats[ST_REJECTED] += 1.0
                continue
            if status == 2 and hist[H_HOLD_OK] < 0.5:  # no torque to go by: halve the sub-step
                hs = max(0.5 * hs_try, H_HOLD_MIN_S)
                stats[ST_REJECTED] += 1.0
                continue
        if status == 1 and not stuck and hs_try <= H_MIN_S and hist[H_VALID] >= 1.0:
            # the last resort before giving up: a slip about to cross zero inside the smallest
            # sub-step, where Newton cannot settle the sign of the clutch torque (the capacity
            # law's torque jumps there): lock up if the capacity holds, else slip on reversed
            slip0 = x[X_W + ENGINE] - x[X_W + PLATE]
            closing = hist[H_A1 + ENGINE] - hist[H_A1 + PLATE]
            if slip0 * closing < 0.0 and abs(slip0) <= 4.0 * hs_try * abs(closing):
                for i in range(N_DOF):
                    v1[i] = x[X_W + i]
                status, t_cl = _solve_step(x, xn, hs_try, Fm, throttle, p, theta, not stuck, v1, d0, nu0, mh, slopes, nw, elem_t, stats, own_work, own_lin, 0.0)
                now_stuck = status == 0
                if status == 2:
                    for i in range(N_DOF):
                        v1[i] = x[X_W + i]
                    status, t_cl = _solve_step(x, xn, hs_try, Fm, throttle, p, theta, stuck, v1, d0, nu0, mh, slopes, nw, elem_t, stats, own_work, own_lin,
                                               1.0 if t_cl > 0.0 else -1.0)
        if status == 2:  # breakaway: slip from here, in the direction the torque pushes
            now_stuck = not stuck  # False (only a stuck step breaks away); not a constant (above)
            for i in range(N_DOF):
                v1[i] = x[X_W + i]
            status, t_cl = _solve_step(x, xn, hs_try, Fm, throttle, p, theta, now_stuck, v1, d0, nu0, mh, slopes, nw, elem_t, stats, own_work, own_lin,
                                       1.0 if t_cl > 0.0 else -1.0)
        elif status == 0 and not now_stuck:
            slip0 = x[X_W + ENGINE] - x[X_W + PLATE]
            slip1 = xn[X_W + ENGINE] - xn[X_W + PLATE]
            if slip0 * slip1 <= 0.0 or abs(slip1) < p[P_CLUTCH_STICK_WINDOW_RAD_S]:
                # the plate reaches the flywheel inside the step: lock up if the static
                # capacity holds them together; else xn keeps the slip, now reversed
                for i in range(N_DOF):
                    v1[i] = xn[X_W + i]
                st2, t2 = _solve_step(x, xn, hs_try, Fm, throttle, p, theta, not now_stuck, v1, d0, nu0, mh, slopes, nw, elem_t, stats, own_work, own_lin, 0.0)
                if st2 == 0:
                    now_stuck = True
                    t_cl = t2
        if status != 0:
            if hs_try <= H_MIN_S:
                stats[ST_FAILED] = FAIL_NEWTON
                return False
            hs = max(0.25 * hs_try, H_MIN_S)  # Newton failed: a much smaller step
            stats[ST_REJECTED] += 1.0
            continue
        err = _error_ratio(x, xn, hist, hs_try, p, pred, atol_nm, rtol)
        if not err < np.inf:  # NaN or inf: no estimate (an extreme element value); never a step size
            if hs_try <= H_MIN_S:
                stats[ST_FAILED] = FAIL_NEWTON
                return False
            hs = max(0.2 * hs_try, H_MIN_S)
            stats[ST_REJECTED] += 1.0
            continue
        if err > 1.0 and hs_try > H_MIN_S:
            hs = max(hs_try * max(0.2, 0.9 * err ** (-1.0 / 3.0)), H_MIN_S)
            stats[ST_REJECTED] += 1.0
            continue
        # accept the sub-step
        stats[ST_SUBSTEPS] += 1.0
        tiny += 1 if hs_try < H_MIN_S else 0
        for i in range(N_DOF):
            hist[H_A2 + i] = hist[H_A1 + i]
            hist[H_A1 + i] = (xn[X_W + i] - x[X_W + i]) * inv_h
        hist[H_H2] = hist[H_H1]
        hist[H_H1] = hs_try
        hist[H_VALID] = min(hist[H_VALID] + 1.0, 2.0)
        for i in range(nx):
            x[i] = xn[i]
        t += hs_try
        F = _clamp_at(F0, target, rate, t)
        stuck = now_stuck
        hist[H_HOLD] = t_cl
        hist[H_HOLD_OK] = 1.0 if stuck else 0.0
        aux[A_CLUTCH] = t_cl
        aux[A_STUCK] = 1.0 if stuck else 0.0
        bookkeeping(z, peaks, elem_t, aux, t0 + t)
        # next size: the error's cube-root law (second-order method), growth at most x2
        grow = 2.0 if err < 0.1 else 0.9 * err ** (-1.0 / 3.0)
        hs = min(max(hs_try, hs) * min(grow, 2.0), h)
    hist[H_NEXT] = hs
    return True


@njit(cache=True, error_model="numpy")
def advance_fast(x, z, u, n_steps, step0, h, p, rec, rec_every, peaks, out_row, stats, hist, budget,
                 atol_nm, rtol, theta, perm, want):
    """Advance ``n_steps`` macro steps of size ``h``; same contract as :func:`kernel.advance`
    (inputs held, records every ``rec_every`` macro steps, peaks at every sub-step,
    ``out_row`` = the final state). ``hist`` (:func:`new_hist` at the start of a run) carries
    the error control between calls; ``stats`` accumulates the work done (ST_* indices).
    Returns the number of macro steps taken: fewer if the state diverged or a step could
    not be solved (``z[Z_DIVERGED]`` set), or once more than ``budget`` sub-steps were taken
    in this call (> 0; so a caller gets control back, e.g. to see Ctrl-C, however small the
    sub-steps get). The error control (``atol_nm``, ``rtol``; ``DEFAULT_*`` above) and ``theta``
    have no defaults on purpose: with an argument left out, numba's dispatcher types every
    argument in Python on each call (0.18 ms against 1.6 us). ``perm`` empty: every record row
    from the whole right-hand side (``record``); else a series row (``record_picked``: channel j
    into column perm[j]) with only the torques of the couplings ``want`` flags evaluated."""
    nx = x.shape[0]
    k1 = np.empty(nx)
    xn = np.empty(nx)
    v1 = np.empty(N_DOF)
    d0 = np.empty(N_CPL)
    nu0 = np.empty(N_CPL)
    mh = np.empty(N_DOF)
    jv = np.empty(N_DOF)
    for i in range(N_DOF):
        jv[i] = 1.0 / p[P_INVJ + i]
    pred = np.empty(N_DOF)
    slopes = np.empty(3)
    nw = np.empty(N_NW)
    elem_t = np.empty(N_CPL)
    aux = np.zeros(N_AUX)
    sub_t = np.empty(N_CPL)
    sub_aux = np.zeros(N_AUX)
    own_work = np.zeros(N_OWN)
    own_lin = np.zeros(N_OWN)

    throttle = min(max(u[U_THROTTLE], 0.0), 1.0)
    target = clamp_target_n(u[U_PEDAL], p)
    rate = p[P_CLUTCH_RATE_N_PER_S]

    substeps0 = stats[ST_SUBSTEPS]
    picked = perm.shape[0]
    done = n_steps
    for s in range(n_steps):
        step = step0 + s
        t = step * h
        F = z[Z_CLAMP]
        if step == 0 or (rec_every > 0 and step % rec_every == 0 and int(z[Z_NREC]) < rec.shape[0]):
            # the state with the RK4 kernel's output definitions
            if step == 0 or picked == 0:
                deriv(x, k1, F, throttle, p, elem_t, aux)
            else:
                coupling_torques(x, p, elem_t, want)
            if step == 0:
                bookkeeping(z, peaks, elem_t, aux, t)
            if rec_every > 0 and step % rec_every == 0 and int(z[Z_NREC]) < rec.shape[0]:
                row = int(z[Z_NREC])
                if picked:
                    record_picked(rec, row, t, x, p, elem_t, perm)
                else:
                    record(rec, row, t, x, k1, p, elem_t, aux)
                z[Z_NREC] = row + 1
        ok = _macro_step(x, xn, h, F, target, rate, throttle, p, theta, t, z, peaks, hist, atol_nm, rtol,
                         sub_aux, v1, d0, nu0, jv, mh, pred, slopes, nw, sub_t, stats,
                         own_work, own_lin)
        z[Z_CLAMP] = _clamp_at(F, target, rate, h)
        total = 0.0
        for i in range(nx):
            total += x[i]
        if not ok or not np.isfinite(total):
            z[Z_DIVERGED] = 1.0
            return s + 1
        if budget > 0 and stats[ST_SUBSTEPS] - substeps0 > budget and s + 1 < n_steps:
            done = s + 1  # the caller goes on with another call
            break

    deriv(x, k1, z[Z_CLAMP], throttle, p, elem_t, aux)
    record(out_row, 0, (step0 + done) * h, x, k1, p, elem_t, aux)
    return done
