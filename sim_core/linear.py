"""Linear model of the free driveline from J2 on: modes and modal-damping synthesis.

Linearised with every lash zone taken up, the clutch damper on its drive stage and the
friction interface removed (so J2 onwards is free and the first mode is rigid).
Stiffness and damping matrices are sums of element contributions k_e g_e g_e^T, where
``g_e`` is the element's deflection gradient (phi_a - ratio * phi_b); the element
damping coefficients are found by non-negative least squares on that same structure.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from .layout import ELEMENTS, INERTIAS, N_DOF, N_ELEM, TYRE_ELEMENTS
from .params import VehicleModel

FREE = tuple(range(1, N_DOF))  # J2 .. J10R


@dataclass(frozen=True)
class LinearModel:
    inertia_kg_m2: np.ndarray  # all 13 inertias
    stiffness_nm_per_rad: np.ndarray  # per element, linearised
    ratio: np.ndarray  # per element, signed for the gear
    gradient: np.ndarray  # (N_ELEM, N_DOF): deflection = gradient @ phi


@dataclass(frozen=True)
class Modes:
    """Result of the modal analysis of the free system (DOFs J2..J10R)."""

    dof_names: tuple[str, ...]
    natural_frequencies_hz: np.ndarray  # ascending; first ~0 (rigid body)
    mode_shapes: np.ndarray  # columns, mass-normalised: Phi^T M Phi = I
    modal_damping_ratios: np.ndarray
    tyre_energy_fraction: np.ndarray  # modal strain-energy share in the tyres
    mass_matrix: np.ndarray
    stiffness_matrix: np.ndarray
    modal_damping_matrix_physical: np.ndarray  # M Phi diag(2 zeta w) Phi^T M
    element_damping_nm_s_per_rad: np.ndarray  # least-squares fit, per element
    fitted_damping_matrix: np.ndarray  # sum c_e g_e g_e^T
    fit_relative_error: float


def inertias(m: VehicleModel, vehicle_in_wheels: bool = True) -> np.ndarray:
    """The 13 inertias. J10 is the tyre belt plus half the vehicle's mass as m R^2 / 2
    (rolling without slip, and the linear model always); ``vehicle_in_wheels=False``
    gives the belt alone, as integrated when the tyres may slip (the mass is then a
    state of its own)."""
    v = m.vehicle
    share = 0.5 * v.mass_kg * v.tyre_radius_m**2 if vehicle_in_wheels else 0.0
    eq = lambda side: side.tyre_belt_inertia_kg_m2 + share  # noqa: E731
    return np.array([
        m.engine.inertia_kg_m2,
        m.clutch.plate_inertia_kg_m2,
        m.gearbox.input_shaft_inertia_kg_m2,
        m.gearbox.driven_gear_inertia_kg_m2,
        m.gearbox.synchro_inertia_kg_m2,
        m.gearbox.output_shaft_inertia_kg_m2,
        m.final_drive.differential_inertia_kg_m2,
        m.left.inboard_joint_inertia_kg_m2, m.right.inboard_joint_inertia_kg_m2,
        m.left.hub_inertia_kg_m2, m.right.hub_inertia_kg_m2,
        eq(m.left), eq(m.right),
    ])


def gear_ratio(m: VehicleModel, gear: str) -> float:
    if gear == "first":
        return m.gearbox.first_gear_ratio
    if gear == "reverse":
        return -m.gearbox.reverse_gear_ratio  # reverse idler flips the direction
    raise ValueError(f"gear must be 'first' or 'reverse', got {gear!r}")


def element_arrays(m: VehicleModel, gear: str = "first"):
    """(ratio, linear stiffness, half-backlash in rad) per element, in ELEMENTS order."""
    g, fd, L, R = m.gearbox, m.final_drive, m.left, m.right
    d = m.damper
    k_drive = d.drive_stage_stiffness_nm_per_deg[d.linearise_stage] * 180.0 / math.pi
    ratio = np.array([1.0, gear_ratio(m, gear), 1.0, 1.0, fd.ratio, 1, 1, 1, 1, 1, 1], dtype=float)
    k = np.array([
        k_drive, g.mesh_stiffness_nm_per_rad, g.synchro_stiffness_nm_per_rad,
        g.output_shaft_stiffness_nm_per_rad, fd.mesh_stiffness_nm_per_rad,
        L.spline_stiffness_nm_per_rad, R.spline_stiffness_nm_per_rad,
        L.halfshaft_stiffness_nm_per_rad, R.halfshaft_stiffness_nm_per_rad,
        L.tyre_stiffness_nm_per_rad, R.tyre_stiffness_nm_per_rad,
    ])
    lash_deg = np.array([
        0.0, g.mesh_half_backlash_deg, g.synchro_half_backlash_deg, 0.0,
        fd.mesh_half_backlash_deg, L.spline_half_backlash_deg, R.spline_half_backlash_deg,
        0.0, 0.0, 0.0, 0.0,
    ])
    return ratio, k, np.radians(lash_deg)


def linear_model(m: VehicleModel, gear: str = "first") -> LinearModel:
    ratio, k, _ = element_arrays(m, gear)
    G = np.zeros((N_ELEM, N_DOF))
    for e, el in enumerate(ELEMENTS):
        G[e, el.a] += 1.0
        G[e, el.b] -= ratio[e]
    return LinearModel(inertias(m), k, ratio, G)


def modes(m: VehicleModel, gear: str = "first") -> Modes:
    lm = linear_model(m, gear)
    idx = list(FREE)
    G = lm.gradient[:, idx]
    M = np.diag(lm.inertia_kg_m2[idx])
    K = G.T @ np.diag(lm.stiffness_nm_per_rad) @ G
    w2, phi = scipy.linalg.eigh(K, M)  # mass-normalised: phi.T @ M @ phi = I
    w2 = np.clip(w2, 0.0, None)
    w = np.sqrt(w2)
    # sign convention: largest component of each mode positive (stable output)
    for j in range(phi.shape[1]):
        if phi[np.argmax(np.abs(phi[:, j])), j] < 0:
            phi[:, j] *= -1.0
    # which modes are tyre-dominated: share of modal strain energy in the tyres
    strain = lm.stiffness_nm_per_rad[:, None] * (G @ phi) ** 2
    total = strain.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        tyre_frac = np.where(total > 0, strain[list(TYRE_ELEMENTS)].sum(axis=0) / total, 0.0)
    dp = m.damping
    zeta = np.where(tyre_frac >= dp.tyre_energy_fraction, dp.tyre_ratio, dp.driveline_ratio)
    zeta[0] = 0.0  # rigid-body mode carries no damping
    C_modal = M @ phi @ np.diag(2.0 * zeta * w) @ phi.T @ M
    c, C_fit, err = fit_element_damping(G, C_modal, phi, w,
                                        c_min=dp.element_min_ratio * element_critical_damping(lm))
    return Modes(
        dof_names=tuple(INERTIAS[i] for i in idx),
        natural_frequencies_hz=w / (2 * math.pi),
        mode_shapes=phi,
        modal_damping_ratios=zeta,
        tyre_energy_fraction=tyre_frac,
        mass_matrix=M,
        stiffness_matrix=K,
        modal_damping_matrix_physical=C_modal,
        element_damping_nm_s_per_rad=c,
        fitted_damping_matrix=C_fit,
        fit_relative_error=err,
    )


def element_critical_damping(lm: LinearModel) -> np.ndarray:
    """Critical damping 2 sqrt(k mu) of each element alone, mu the reduced inertia of its
    two ends seen in its deflection phi_a - r phi_b [N m s/rad]."""
    mu = np.empty(len(ELEMENTS))
    for e, el in enumerate(ELEMENTS):
        r = lm.ratio[e]
        mu[e] = 1.0 / (1.0 / lm.inertia_kg_m2[el.a] + r * r / lm.inertia_kg_m2[el.b])
    return 2.0 * np.sqrt(lm.stiffness_nm_per_rad * mu)


def fit_element_damping(G: np.ndarray, C_target: np.ndarray, phi: np.ndarray, w: np.ndarray,
                        c_min: np.ndarray | None = None):
    """One damper per element, at least ``c_min`` (default 0), so that
    sum_e c_e g_e g_e^T ~ C_target.

    Least squares on the damping matrix's own structure (one coefficient per element),
    with the residual taken in modal coordinates, entry (i, j) scaled by
    w_1 / (2 w_i w_j) (w_1 = lowest flexible mode). Why: in plain physical coordinates
    the entries of the stiff kHz mesh modes are orders of magnitude larger, and the fit
    leaves the 1-6 Hz modes that carry the snap-start almost undamped. Viscous element
    dampers cannot give one damping ratio from 1 Hz to kHz, so the weighting favours the
    low modes (their ratios land near the targets) and lets the kHz modes, irrelevant to
    the peaks, come out over-damped. ``achieved_damping_ratios`` reports what results.
    The lower bound keeps the fit from leaving an element undamped (it puts the stiff
    gear meshes at exactly 0 otherwise, and their lash then rattles for ever).
    """
    flex = np.flatnonzero(w > 1e-6 * max(float(w.max()), 1.0))
    pf = phi[:, flex]
    wf = w[flex]
    scale = wf[0] / (2.0 * np.outer(wf, wf))
    iu = np.triu_indices(flex.size)
    target = (pf.T @ C_target @ pf * scale)[iu]
    A = np.stack([((pf.T @ np.outer(g, g) @ pf) * scale)[iu] for g in G], axis=1)
    lo = np.zeros(G.shape[0]) if c_min is None else np.asarray(c_min, dtype=float)
    if not lo.any():
        c, _ = scipy.optimize.nnls(A, target)
    else:  # bounded least squares; the same problem as NNLS with the floor moved up
        c = scipy.optimize.lsq_linear(A, target, bounds=(lo, np.inf), method="bvls", tol=1e-12).x
    C_fit = G.T @ np.diag(c) @ G
    norm = float(np.linalg.norm(target))
    err = float(np.linalg.norm(A @ c - target) / norm) if norm > 0 else 0.0
    return c, C_fit, err


def achieved_damping_ratios(md: "Modes") -> np.ndarray:
    """Modal damping ratios the fitted element dampers really give (diagonal part)."""
    w = 2 * math.pi * md.natural_frequencies_hz
    d = np.einsum("ij,ik,kj->j", md.mode_shapes, md.fitted_damping_matrix, md.mode_shapes)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(w > 0, d / (2 * w), 0.0)
