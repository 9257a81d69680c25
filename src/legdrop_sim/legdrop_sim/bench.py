"""The bench around the paper's leg, by its old import path.

The bench model lives in modules with one job each: :mod:`legdrop_sim.effects`
(the bench's parameters: friction, the foot and its pad, the orifice
damper), :mod:`legdrop_sim.dynamics` (the two-body leg's forces and
events), :mod:`legdrop_sim.fall` (a free fall through its contacts and
bounces), :mod:`legdrop_sim.hand` (the leg moved by hand) and
:mod:`legdrop_sim.truth` (the true figures of a contact). This module
re-exports their public names so that ``from legdrop_sim.bench import ...``
keeps working.
"""

from legdrop_sim.dynamics import (
    EXT,
    FLEX,
    MODE_NAMES,
    N_STATES,
    OPEN,
    REST_J,
    STICK,
    V_FOOT,
    V_HIP,
    W_COULOMB,
    W_LOOP,
    W_PAD,
    W_STOP,
    W_VISCOUS,
    Y_FOOT,
    Y_HIP,
    LegDynamics,
)
from legdrop_sim.effects import (
    REFERENCE_PISTON_SPEED_MPS,
    REFERENCE_TOUCH_DOWN_SPEED_MPS,
    BenchEffects,
    BenchError,
    OrificeLaw,
    pad_damping_spm,
    pad_restitution_of,
)
from legdrop_sim.fall import MAX_FALL_S, MAX_PHASES, Fall, FallEvent, simulate_fall
from legdrop_sim.hand import HAND_GRID_S, HandMotion, Move, hand_motion
from legdrop_sim.truth import ContactTruth

__all__ = [
    "EXT", "FLEX", "HAND_GRID_S", "MAX_FALL_S", "MAX_PHASES", "MODE_NAMES", "N_STATES", "OPEN",
    "REFERENCE_PISTON_SPEED_MPS", "REFERENCE_TOUCH_DOWN_SPEED_MPS", "REST_J", "STICK", "V_FOOT",
    "V_HIP", "W_COULOMB", "W_LOOP", "W_PAD", "W_STOP", "W_VISCOUS", "Y_FOOT", "Y_HIP",
    "BenchEffects", "BenchError", "ContactTruth", "Fall", "FallEvent", "HandMotion",
    "LegDynamics", "Move", "OrificeLaw", "hand_motion", "pad_damping_spm", "pad_restitution_of",
    "simulate_fall",
]  # fmt: skip
