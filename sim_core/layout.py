"""Topology of the lumped driveline: which inertias, which couplings, in what order.

Indices here are the single source of truth for the state vector, the compiled
kernel, the linear model and every output channel.
"""
from __future__ import annotations

from dataclasses import dataclass

# Inertias, as numbered in the paper's figure (J8..J10 come as left/right pairs).
INERTIAS = (
    "J1", "J2", "J3", "J4", "J5", "J6", "J7",
    "J8L", "J8R", "J9L", "J9R", "J10L", "J10R",
)
INERTIA_NAMES = {
    "J1": "engine + flywheel",
    "J2": "clutch friction plate",
    "J3": "gearbox input shaft",
    "J4": "first driven gear",
    "J5": "first synchroniser",
    "J6": "output shaft",
    "J7": "differential",
    "J8L": "inboard joint LH", "J8R": "inboard joint RH",
    "J9L": "wheel hub LH", "J9R": "wheel hub RH",
    "J10L": "tyre belt + vehicle LH", "J10R": "tyre belt + vehicle RH",
}
N_DOF = len(INERTIAS)
ENGINE, PLATE, INPUT, DRIVEN, SYNCHRO, OUTPUT, DIFF = range(7)
JOINT_L, JOINT_R, HUB_L, HUB_R, TYRE_L, TYRE_R = range(7, 13)


@dataclass(frozen=True)
class Element:
    """A spring-damper coupling: deflection = phi[a] - ratio * phi[b]."""

    name: str
    a: int
    b: int
    geared: bool  # ratio applies (set per gear at build time)
    lash: bool
    description: str


# J1-J2 is the friction interface, handled by the clutch law, not listed here.
ELEMENTS = (
    Element("clutch_damper", PLATE, INPUT, False, False, "J2-J3 multi-stage damper springs"),
    Element("gear_mesh", INPUT, DRIVEN, True, True, "J3-J4 first-gear mesh"),
    Element("synchro", DRIVEN, SYNCHRO, False, True, "J4-J5 synchroniser / dog engagement"),
    Element("output_shaft", SYNCHRO, OUTPUT, False, False, "J5-J6 output shaft"),
    Element("final_drive", OUTPUT, DIFF, True, True, "J6-J7 final-drive mesh"),
    Element("spline_lh", DIFF, JOINT_L, False, True, "J7-J8L differential spline LH"),
    Element("spline_rh", DIFF, JOINT_R, False, True, "J7-J8R differential spline RH"),
    Element("driveshaft_lh", JOINT_L, HUB_L, False, False, "J8L-J9L half-shaft LH"),
    Element("driveshaft_rh", JOINT_R, HUB_R, False, False, "J8R-J9R half-shaft RH"),
    Element("tyre_lh", HUB_L, TYRE_L, False, False, "J9L-J10L tyre LH"),
    Element("tyre_rh", HUB_R, TYRE_R, False, False, "J9R-J10R tyre RH"),
)
N_ELEM = len(ELEMENTS)
ELEMENT_INDEX = {e.name: i for i, e in enumerate(ELEMENTS)}
DAMPER = ELEMENT_INDEX["clutch_damper"]
SHAFT_L = ELEMENT_INDEX["driveshaft_lh"]
SHAFT_R = ELEMENT_INDEX["driveshaft_rh"]
TYRE_ELEMENTS = (ELEMENT_INDEX["tyre_lh"], ELEMENT_INDEX["tyre_rh"])

GEARS = ("first", "reverse")
