"""Many parameter variants per compiled call: the 10 us RK4 kernel in lock step across N
variants, laid out so that the compiler vectorises across them.

Every array is variant-minor: the state is ``X[N_X, N]``, the packed parameters
``P[N_P, N]`` (one :func:`kernel.pack` vector per column), so ``X[i, :]`` is contiguous
and each statement of the right-hand side below is a short loop over the variants, with
every branch of :func:`kernel.deriv` written as a select. The arithmetic is the scalar
kernel's, operation for operation, so a variant run here equals its single run (a test
holds them to 1e-9). Why not one loop over variants calling the scalar code: its
branches and table searches keep the compiler from vectorising it.

Python side: :func:`simulate_many` runs scenarios of one timing (duration, release time,
record interval) for a list of parameter sets and returns one History each.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import kernel as K
from .layout import N_DOF, N_ELEM

EA = K.EA
EB = K.EB
# scratch rows (each a vector over the variants)
(S_TDMP, S_Q, S_DMPX, S_TFULL, S_TFRIC, S_UGOV, S_UIDLE, S_U, S_TENG, S_TDRV, S_SLIP, S_CAPS, S_CAPK,
 S_TCL, S_STUCK, S_TRDL, S_TRDR, S_CNT, S_X0, S_X1, S_Y0, S_Y1, S_TMP, S_GOV) = range(24)
N_SCR = 24


@njit(cache=True, error_model="numpy", _nrt=False)
def _interp_v(xr, P, o, n, out, S, N):
    """out[v] = kernel.interp(S[xr, v], P[:, v], o, n) for every variant, branch-free.

    The scalar search stops at the first breakpoint i >= 1 with xs[i] >= x; here each
    breakpoint in turn takes over the segment while x lies above it, so the last one to
    do so is that segment (exact copies: the same numbers enter the same formula)."""
    x = S[xr]
    x0 = S[S_X0]
    x1 = S[S_X1]
    y0 = S[S_Y0]
    y1 = S[S_Y1]
    for v in range(N):
        x0[v] = P[o, v]
        x1[v] = P[o + 1, v]
        y0[v] = P[o + n, v]
        y1[v] = P[o + n + 1, v]
    for j in range(1, n - 1):
        xa = P[o + j]
        xb = P[o + j + 1]
        ya = P[o + n + j]
        yb = P[o + n + j + 1]
        for v in range(N):
            above = xa[v] < x[v]
            x0[v] = xa[v] if above else x0[v]
            x1[v] = xb[v] if above else x1[v]
            y0[v] = ya[v] if above else y0[v]
            y1[v] = yb[v] if above else y1[v]
    lo = P[o]
    hi = P[o + n - 1]
    ylo = P[o + n]
    yhi = P[o + 2 * n - 1]
    for v in range(N):
        xv = x[v]
        mid = y0[v] + (y1[v] - y0[v]) * (xv - x0[v]) / (x1[v] - x0[v])
        top = yhi[v] if xv >= hi[v] else mid
        out[v] = ylo[v] if xv <= lo[v] else top


_sat = K._sat


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _cpl(d, dv, k, c, bl):
    """kernel._coupling as selects: (torque, damper power)."""
    contact = d > bl or d < -bl
    t = (k * (d - bl) + c * dv if d > bl else k * (d + bl) + c * dv) if contact else 0.0
    return t, (c * dv * dv if contact else 0.0)


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _road(w, R, v0, roll, veps, aero, grade):
    vel = w * R
    rel = vel - v0
    return (roll * _sat(vel / veps) + aero * rel * abs(rel) + grade) * R


@njit(cache=True, error_model="numpy", _nrt=False)
def deriv_v(X, DX, F, THR, P, ET, AUX, S, Q, N):
    """kernel.deriv for every variant: X, DX [N_X, N]; F, THR [N]; ET [N_ELEM, N];
    AUX [N_AUX, N]; S scratch [N_SCR, N] (Q unused, kept for the signature).

    The two table look-ups run first as their own loops; everything else is one loop
    over the variants whose body is kernel.deriv with its branches as selects."""
    o = K.P_TABLES
    n_dmp = int(P[K.SC_N_DMP, 0])
    n_fl = int(P[K.SC_N_FL, 0])
    for v in range(N):
        S[S_DMPX, v] = X[1, v] - X[2, v]
    _interp_v(S_DMPX, P, o, n_dmp, S[S_TMP], S, N)
    for v in range(N):
        S[S_GOV, v] = X[K.X_W, v]
    _interp_v(S_GOV, P, o + 2 * n_dmp, n_fl, S[S_TFULL], S, N)
    ij = K.P_INVJ
    er = K.P_ER
    ek = K.P_EK
    ec = K.P_EC
    eb = K.P_EBL
    xs_hi_i = o + n_dmp - 1
    ys_hi_i = o + 2 * n_dmp - 1
    ys_lo_i = o + n_dmp
    for v in range(N):
        f1 = X[0, v]
        f2 = X[1, v]
        f3 = X[2, v]
        f4 = X[3, v]
        f5 = X[4, v]
        f6 = X[5, v]
        f7 = X[6, v]
        f8l = X[7, v]
        f8r = X[8, v]
        f9l = X[9, v]
        f9r = X[10, v]
        f10l = X[11, v]
        f10r = X[12, v]
        w1 = X[13, v]
        w2 = X[14, v]
        w3 = X[15, v]
        w4 = X[16, v]
        w5 = X[17, v]
        w6 = X[18, v]
        w7 = X[19, v]
        w8l = X[20, v]
        w8r = X[21, v]
        w9l = X[22, v]
        w9r = X[23, v]
        w10l = X[24, v]
        w10r = X[25, v]
        gi = X[K.X_GOV, v]
        i1 = P[er + 1, v]
        ifd = P[er + 4, v]
        # damper (table, stops) and the ten dead-band couplings
        d = f2 - f3
        kst = P[K.SC_DMP_KSTOP, v]
        xs_hi = P[xs_hi_i, v]
        xs_lo = P[o, v]
        above = P[ys_hi_i, v] + kst * (d - xs_hi)
        below = P[ys_lo_i, v] + kst * (d - xs_lo)
        spring = above if d >= xs_hi else (below if d <= xs_lo else S[S_TMP, v])
        c_dmp = P[ec, v]
        t_dmp = spring + c_dmp * (w2 - w3)
        q = c_dmp * (w2 - w3) * (w2 - w3)
        t_gear, q1 = _cpl(f3 - i1 * f4, w3 - i1 * w4, P[ek + 1, v], P[ec + 1, v], P[eb + 1, v])
        t_syn, q2 = _cpl(f4 - f5, w4 - w5, P[ek + 2, v], P[ec + 2, v], P[eb + 2, v])
        t_out, q3 = _cpl(f5 - f6, w5 - w6, P[ek + 3, v], P[ec + 3, v], P[eb + 3, v])
        t_fd, q4 = _cpl(f6 - ifd * f7, w6 - ifd * w7, P[ek + 4, v], P[ec + 4, v], P[eb + 4, v])
        t_spl, q5 = _cpl(f7 - f8l, w7 - w8l, P[ek + 5, v], P[ec + 5, v], P[eb + 5, v])
        t_spr, q6 = _cpl(f7 - f8r, w7 - w8r, P[ek + 6, v], P[ec + 6, v], P[eb + 6, v])
        t_shl, q7 = _cpl(f8l - f9l, w8l - w9l, P[ek + 7, v], P[ec + 7, v], P[eb + 7, v])
        t_shr, q8 = _cpl(f8r - f9r, w8r - w9r, P[ek + 8, v], P[ec + 8, v], P[eb + 8, v])
        t_tyl, q9 = _cpl(f9l - f10l, w9l - w10l, P[ek + 9, v], P[ec + 9, v], P[eb + 9, v])
        t_tyr, q10 = _cpl(f9r - f10r, w9r - w10r, P[ek + 10, v], P[ec + 10, v], P[eb + 10, v])
        damp_power = q + q1 + q2 + q3 + q4 + q5 + q6 + q7 + q8 + q9 + q10
        # engine (kernel.engine_torque)
        t_full = S[S_TFULL, v]
        t_fric = (P[K.SC_FRIC0, v] + P[K.SC_FRIC1, v] * abs(w1)) * _sat(w1)
        u_gov = P[K.SC_GOV_KP, v] * (P[K.SC_GOV_W, v] - w1) + gi
        u_gov = min(max(u_gov, 0.0), 1.0)
        u_idle = P[K.SC_IDLE_KP, v] * (P[K.SC_IDLE_W, v] - w1) + P[K.SC_IDLE_FF, v]
        u_idle = min(max(u_idle, 0.0), 1.0)
        thr = THR[v]
        u = max(min(thr, u_gov), u_idle)
        t_drv = max(thr, u_idle) * t_full - t_fric
        t_eng = u * t_full - t_fric
        # clutch: Karnopp window, the slip-torque law
        slip = w1 - w2
        fn = F[v]
        cap_s = P[K.SC_FACES_R, v] * P[K.SC_MU_S, v] * fn
        mu_k = P[K.SC_MU_K, v] + P[K.SC_MU_GRAD, v] * abs(slip) * P[K.SC_REFF, v]
        mu_k = mu_k if mu_k > 0.0 else 0.0
        cap_k = P[K.SC_FACES_R, v] * mu_k * fn
        j1 = P[K.SC_J1, v]
        j2 = P[K.SC_J2, v]
        t_need = (j2 * t_eng + j1 * t_dmp) / (j1 + j2)
        holds = abs(t_need) <= cap_s
        t_stick = t_need if holds else (cap_s if t_need > 0.0 else -cap_s)
        t_mag = min(cap_k, abs(t_drv)) if P[K.SC_LAW, v] == K.LAW_ENGINE_LIMITED else cap_k
        t_slip = t_mag if slip > 0.0 else -t_mag
        in_window = abs(slip) < P[K.SC_WINDOW, v]
        t_cl = t_stick if in_window else t_slip
        # road loads
        R = P[K.SC_R, v]
        v0 = P[K.SC_V0, v]
        roll = P[K.SC_ROLL_N, v]
        veps = P[K.SC_VEPS, v]
        aero = P[K.SC_AERO_K, v]
        grade = P[K.SC_GRADE_N, v]
        t_rdl = _road(w10l, R, v0, roll, veps, aero, grade)
        t_rdr = _road(w10r, R, v0, roll, veps, aero, grade)
        # equations of motion
        DX[0, v] = w1
        DX[1, v] = w2
        DX[2, v] = w3
        DX[3, v] = w4
        DX[4, v] = w5
        DX[5, v] = w6
        DX[6, v] = w7
        DX[7, v] = w8l
        DX[8, v] = w8r
        DX[9, v] = w9l
        DX[10, v] = w9r
        DX[11, v] = w10l
        DX[12, v] = w10r
        DX[13, v] = (t_eng - t_cl) * P[ij + 0, v]
        DX[14, v] = (t_cl - t_dmp) * P[ij + 1, v]
        DX[15, v] = (t_dmp - t_gear) * P[ij + 2, v]
        DX[16, v] = (i1 * t_gear - t_syn) * P[ij + 3, v]
        DX[17, v] = (t_syn - t_out) * P[ij + 4, v]
        DX[18, v] = (t_out - t_fd) * P[ij + 5, v]
        DX[19, v] = (ifd * t_fd - t_spl - t_spr) * P[ij + 6, v]
        DX[20, v] = (t_spl - t_shl) * P[ij + 7, v]
        DX[21, v] = (t_spr - t_shr) * P[ij + 8, v]
        DX[22, v] = (t_shl - t_tyl) * P[ij + 9, v]
        DX[23, v] = (t_shr - t_tyr) * P[ij + 10, v]
        DX[24, v] = (t_tyl - t_rdl) * P[ij + 11, v]
        DX[25, v] = (t_tyr - t_rdr) * P[ij + 12, v]
        err = P[K.SC_GOV_W, v] - w1
        hold = (err > 0.0 and (gi >= 1.0 or u_gov >= 1.0 or thr < u_gov)) or \
            (err < 0.0 and (gi <= 0.0 or u_gov <= 0.0))
        DX[K.X_GOV, v] = 0.0 if hold else P[K.SC_GOV_KI, v] * err
        DX[K.X_EN + 0, v] = t_eng * w1
        DX[K.X_EN + 1, v] = t_cl * slip
        DX[K.X_EN + 2, v] = damp_power
        DX[K.X_EN + 3, v] = t_rdl * w10l + t_rdr * w10r
        ET[0, v] = t_dmp
        ET[1, v] = t_gear
        ET[2, v] = t_syn
        ET[3, v] = t_out
        ET[4, v] = t_fd
        ET[5, v] = t_spl
        ET[6, v] = t_spr
        ET[7, v] = t_shl
        ET[8, v] = t_shr
        ET[9, v] = t_tyl
        ET[10, v] = t_tyr
        AUX[K.A_CLUTCH, v] = t_cl
        AUX[K.A_SLIP, v] = slip
        AUX[K.A_CAPK, v] = cap_k
        AUX[K.A_CAPS, v] = cap_s
        AUX[K.A_STUCK, v] = 1.0 if (in_window and holds) else 0.0
        AUX[K.A_TE, v] = t_eng
        AUX[K.A_THR, v] = u
        AUX[K.A_TDRV, v] = t_drv


@njit(cache=True, error_model="numpy", _nrt=False)
def _bookkeeping_v(Z, PEAKS, ET, AUX, t, N):
    """kernel._bookkeeping for every variant (peaks, lock-up time, re-slips)."""
    for e in range(N_ELEM + 1):
        for v in range(N):
            val = ET[e, v] if e < N_ELEM else AUX[K.A_CLUTCH, v]
            up = val > PEAKS[e, 0, v]
            PEAKS[e, 0, v] = val if up else PEAKS[e, 0, v]
            PEAKS[e, 1, v] = t if up else PEAKS[e, 1, v]
            down = val < PEAKS[e, 2, v]
            PEAKS[e, 2, v] = val if down else PEAKS[e, 2, v]
            PEAKS[e, 3, v] = t if down else PEAKS[e, 3, v]
    for v in range(N):
        stuck = AUX[K.A_STUCK, v]
        was = Z[K.Z_STUCK, v]
        locks = stuck > 0.5 and was < 0.5
        breaks = stuck < 0.5 and was > 0.5
        Z[K.Z_LOCK_T, v] = t if locks else Z[K.Z_LOCK_T, v]
        Z[K.Z_BREAKAWAY, v] += 1.0 if breaks else 0.0
        Z[K.Z_STUCK, v] = stuck


@njit(cache=True, error_model="numpy")
def advance_v(X, Z, U, n_steps, step0, h, P, REC, rec_every, PEAKS, DIV_STEP):
    """``n_steps`` RK4 steps for every variant; the contract of :func:`kernel.advance` per
    column (REC[v, row, channel], PEAKS[row, col, v]). A variant whose state becomes
    non-finite is frozen and its step noted in DIV_STEP[v] (-1 = fine)."""
    N = X.shape[1]
    nx = K.X_V  # rolling without slip: the contact states (X_V...) are not integrated
    K1 = np.empty((nx, N))
    K2 = np.empty((nx, N))
    K3 = np.empty((nx, N))
    K4 = np.empty((nx, N))
    XT = np.empty((nx, N))
    ET = np.empty((N_ELEM, N))
    AUX = np.empty((K.N_AUX, N))
    ET2 = np.empty((N_ELEM, N))
    AUX2 = np.empty((K.N_AUX, N))
    S = np.empty((N_SCR, N))
    Q = np.empty((N_ELEM, N))
    F = np.empty(N)
    THR = np.empty(N)
    target = np.empty(N)
    dF = np.empty(N)
    live = np.empty(N)
    _, _, o_rel = K._tables(P[:, 0])
    n_rel = int(P[K.SC_N_REL, 0])
    for v in range(N):
        pedal = min(max(U[K.U_PEDAL, v], 0.0), 1.0)
        THR[v] = min(max(U[K.U_THROTTLE, v], 0.0), 1.0)
        target[v] = P[K.SC_FMAX, v] * K.interp(pedal, P[:, v], o_rel, n_rel)
        dF[v] = P[K.SC_RATE, v] * h
        live[v] = 1.0 if DIV_STEP[v] < 0 else 0.0
    half = 0.5 * h
    sixth = h / 6.0
    for s in range(n_steps):
        step = step0 + s
        t = step * h
        for v in range(N):
            Fv = Z[K.Z_CLAMP, v]
            Fv += min(max(target[v] - Fv, -dF[v]), dF[v])
            Z[K.Z_CLAMP, v] = Fv
            F[v] = Fv
        deriv_v(X, K1, F, THR, P, ET, AUX, S, Q, N)
        _bookkeeping_v(Z, PEAKS, ET, AUX, t, N)
        if rec_every > 0 and step % rec_every == 0:
            row = int(Z[K.Z_NREC, 0])
            if row < REC.shape[1]:
                for v in range(N):
                    K._record(REC[v], row, t, X[:, v], K1[:, v], P[:, v], ET[:, v], AUX[:, v])
                    Z[K.Z_NREC, v] = row + 1
        for i in range(nx):
            for v in range(N):
                XT[i, v] = X[i, v] + half * K1[i, v]
        deriv_v(XT, K2, F, THR, P, ET2, AUX2, S, Q, N)
        for i in range(nx):
            for v in range(N):
                XT[i, v] = X[i, v] + half * K2[i, v]
        deriv_v(XT, K3, F, THR, P, ET2, AUX2, S, Q, N)
        for i in range(nx):
            for v in range(N):
                XT[i, v] = X[i, v] + h * K3[i, v]
        deriv_v(XT, K4, F, THR, P, ET2, AUX2, S, Q, N)
        for v in range(N):
            S[S_TMP, v] = 0.0
        for i in range(nx):
            for v in range(N):
                new = X[i, v] + sixth * (K1[i, v] + 2.0 * K2[i, v] + 2.0 * K3[i, v] + K4[i, v])
                X[i, v] = new if live[v] > 0.5 else X[i, v]
                S[S_TMP, v] += new
        for v in range(N):  # any NaN/inf in the new state makes its sum non-finite
            if live[v] > 0.5 and not np.isfinite(S[S_TMP, v]):
                live[v] = 0.0
                DIV_STEP[v] = step
                Z[K.Z_DIVERGED, v] = 1.0
    return n_steps


# -- Python side ----------------------------------------------------------------------------
def simulate_many(scenarios, params_list, *, step_s: float = 1e-5):
    """Run each (scenario, parameter set) pair to its end, all in lock step, and return one
    History each (or a SimulationDiverged instance for a variant that diverged). The
    scenarios must share duration, release time and record interval; their other fields
    (ramp, engine speed, gear, throttle, initial speed) and the parameter sets may differ,
    as long as the tables (damper stages, full-load and release curves) have equal sizes."""
    from .batch import simulator_for
    from .history import History
    from .simulator import SimulationDiverged

    if len(scenarios) != len(params_list) or not scenarios:
        raise ValueError("simulate_many needs as many scenarios as parameter sets (at least one)")
    s0 = scenarios[0]
    for sc in scenarios:
        if (sc.duration_s, sc.pedal_release_s, sc.record_interval_s) != (s0.duration_s, s0.pedal_release_s,
                                                                          s0.record_interval_s):
            raise ValueError("simulate_many: scenarios differ in duration, release time or record interval")
    if any(p.tyre_road is not None for p in params_list):
        raise ValueError("simulate_many: a parameter set with tyre-road slip (tyre_road) runs one at a time")
    sims = [simulator_for(sc, p, step_s=step_s) for sc, p in zip(scenarios, params_list)]
    sizes = {s._p.size for s in sims}
    layouts = {(int(s._p[K.SC_N_DMP]), int(s._p[K.SC_N_FL]), int(s._p[K.SC_N_REL])) for s in sims}
    if len(sizes) != 1 or len(layouts) != 1:
        raise ValueError("simulate_many: the parameter sets' tables differ in size; run them separately")
    N = len(sims)
    X = np.ascontiguousarray(np.stack([s._x for s in sims], axis=1))
    Z = np.ascontiguousarray(np.stack([s._z for s in sims], axis=1))
    U = np.ascontiguousarray(np.stack([s._u for s in sims], axis=1))
    P = np.ascontiguousarray(np.stack([s._p for s in sims], axis=1))
    PEAKS = np.ascontiguousarray(np.stack([s._peaks for s in sims], axis=2))
    div = np.full(N, -1, dtype=np.int64)
    rec_every = sims[0]._rec_every
    chunks = []
    step = 0

    def run_to(t_s: float) -> None:
        nonlocal step
        n = int(math.floor(t_s / step_s + 1e-9)) - step
        if n <= 0:
            return
        rec = np.empty((N, n // rec_every + 2, K.N_CH))
        Z[K.Z_NREC, :] = 0
        advance_v(X, Z, U, n, step, step_s, P, rec, rec_every, PEAKS, div)
        chunks.append(rec[:, :int(Z[K.Z_NREC, 0])])
        step += n

    run_to(s0.pedal_release_s)
    U[K.U_PEDAL, :] = 0.0  # the foot slips off the pedal
    run_to(s0.duration_s)
    data = np.concatenate(chunks, axis=1) if chunks else np.empty((N, 0, K.N_CH))
    out = []
    for v, (sim, sc) in enumerate(zip(sims, scenarios)):
        if div[v] >= 0:
            out.append(SimulationDiverged(f"variant {v}: simulation diverged at t = {div[v] * step_s:.6f} s"))
            continue
        stuck = Z[K.Z_STUCK, v] > 0.5
        out.append(History(data=data[v], peaks=PEAKS[:, :, v].copy(),
                           lockup_time_s=float(Z[K.Z_LOCK_T, v]) if stuck else None,
                           breakaways=int(Z[K.Z_BREAKAWAY, v]), step_s=step_s, params=sim.params,
                           gear=sim.initial.gear, integrator="rk4"))
    return out
