"""Humanoid constants in one place: geom shapes, densities, PHC PD gains, contact kinds.

Geometry follows the PHC/PULSE SMPL humanoid (``smpl_humanoid.xml`` as shipped by PHC and
ProtoMotions, REFERENCE.md §2): capsules for limbs and spine running along the bone to the
body's child, boxes for pelvis, feet, toes, head and hands. Box centres and half sizes are the
neutral-shape values in the body frame (Z-up, x forward, y left); for other shapes the builder
scales them by the ratio of a reference bone's length (``BOX_SCALE_BONE``).

Masses come from geom volume x density, as in PHC. The densities reproduce REFERENCE.md's masses
(thigh 7.5 kg, shank 3.6, chest 9.6, torso 4.4, spine 3.9, head 4.3, upper arm 1.9, forearm 1.1,
wrist 0.31, hand 0.16); the pelvis density is raised so the pelvis weighs 16.2 kg as in
SMPLOlympics' ``smpl_humanoid_pp.xml`` (total ~74 kg for the neutral shape, without racket).
"""

from __future__ import annotations

from lma_core.skeleton.smpl import BODY_NAMES

HINGE_AXES = ("x", "y", "z")
"""Each non-root body has three hinges about its local x, y, z axes, in this order."""

NUM_BODIES = len(BODY_NAMES)
NUM_DOF_JOINTS = NUM_BODIES - 1
NUM_ACTUATORS = 3 * NUM_DOF_JOINTS
"""69 actuated hinges per humanoid (23 joints x 3)."""
NQ_HUMANOID = 7 + NUM_ACTUATORS
NV_HUMANOID = 6 + NUM_ACTUATORS

CAPSULES: dict[str, tuple[float, str, float, float]] = {
    # body: (radius, child body whose offset gives the bone, start fraction, end fraction)
    "L_Hip": (0.0615, "L_Knee", 0.2, 0.8),
    "L_Knee": (0.0541, "L_Ankle", 0.2, 0.8),
    "R_Hip": (0.0606, "R_Knee", 0.2, 0.8),
    "R_Knee": (0.0541, "R_Ankle", 0.2, 0.8),
    "Torso": (0.0769, "Spine", 0.45, 0.55),
    "Spine": (0.0755, "Chest", 0.45, 0.55),
    "Chest": (0.1002, "Neck", 0.32, 0.39),
    "Neck": (0.0436, "Head", 0.2, 0.8),
    "L_Thorax": (0.0521, "L_Shoulder", 0.2, 0.8),
    "L_Shoulder": (0.0517, "L_Elbow", 0.2, 0.8),
    "L_Elbow": (0.0405, "L_Wrist", 0.2, 0.8),
    "L_Wrist": (0.0318, "L_Hand", 0.2, 0.8),
    "R_Thorax": (0.0511, "R_Shoulder", 0.2, 0.8),
    "R_Shoulder": (0.0531, "R_Elbow", 0.2, 0.8),
    "R_Elbow": (0.0408, "R_Wrist", 0.2, 0.8),
    "R_Wrist": (0.0326, "R_Hand", 0.2, 0.8),
}
"""Capsule geoms: radius and the 20 %-80 % (spine: middle) span of the bone to the child."""

BOXES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    # body: (centre in the body frame, half sizes)
    "Pelvis": ((-0.0055, 0.0, -0.0121), (0.083, 0.1069, 0.0722)),
    "L_Ankle": ((0.0242, 0.0233, -0.0239), (0.085, 0.0483, 0.0464)),
    "L_Toe": ((0.0248, -0.0030, 0.0055), (0.0496, 0.0478, 0.02)),
    "R_Ankle": ((0.0256, -0.0212, -0.0174), (0.0865, 0.0483, 0.0478)),
    "R_Toe": ((0.0227, 0.0042, 0.0045), (0.0493, 0.0479, 0.0216)),
    "Head": ((-0.0116, -0.0042, 0.0876), (0.076, 0.0606, 0.1154)),
    "L_Hand": ((-0.0058, 0.0493, 0.0010), (0.0538, 0.0585, 0.0158)),
    "R_Hand": ((-0.0079, -0.0462, -0.0009), (0.0546, 0.0569, 0.0164)),
}
"""Box geoms of the neutral shape."""

BOX_SCALE_BONE: dict[str, tuple[str, str]] = {
    # body: (bone a, bone b); the box scales with |offset(a) - offset(b)| (b "" = the origin)
    "Pelvis": ("L_Hip", "R_Hip"),
    "L_Ankle": ("L_Toe", ""),
    "L_Toe": ("L_Toe", ""),
    "R_Ankle": ("R_Toe", ""),
    "R_Toe": ("R_Toe", ""),
    "Head": ("Head", ""),
    "L_Hand": ("L_Hand", ""),
    "R_Hand": ("R_Hand", ""),
}
"""Which bone length scales each box when the shape differs from the neutral one."""

DENSITY: dict[str, float] = {
    "Pelvis": 3161.0,  # 16.2 kg over the neutral pelvis box (5.125 dm^3), SMPLOlympics pp
    "L_Hip": 2040.816327, "R_Hip": 2040.816327,
    "L_Knee": 1234.567901, "R_Knee": 1234.567901,
    "Torso": 2040.816327, "Spine": 2040.816327, "Chest": 2040.816327,
    "L_Hand": 402.0, "R_Hand": 392.0,  # 0.16 kg hands (REFERENCE.md) over the PHC hand boxes
}
"""Geom density (kg/m^3) per body; bodies not listed use ``DEFAULT_DENSITY``."""

DEFAULT_DENSITY = 1000.0

FOOT_BODIES = ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")
"""Bodies whose floor contacts are normal footing (every other body touching the floor is a fall)."""

PHC_GAINS: dict[str, tuple[float, float, float]] = {
    # body: (kp, kd, force limit) for each of its three hinges (PHC, REFERENCE.md §2)
    **{b: (800.0, 80.0, 500.0) for b in ("L_Hip", "L_Knee", "L_Ankle", "R_Hip", "R_Knee", "R_Ankle")},
    **{b: (500.0, 50.0, 500.0) for b in ("L_Toe", "R_Toe")},
    **{b: (1000.0, 100.0, 500.0) for b in ("Torso", "Spine", "Chest")},
    **{b: (500.0, 50.0, 250.0) for b in ("Neck", "Head")},
    **{b: (500.0, 50.0, 500.0) for b in ("L_Thorax", "R_Thorax", "L_Shoulder", "R_Shoulder")},
    **{b: (500.0, 50.0, 150.0) for b in ("L_Elbow", "R_Elbow")},
    **{b: (300.0, 30.0, 150.0) for b in ("L_Wrist", "R_Wrist", "L_Hand", "R_Hand")},
}
"""PHC PD gains per body; every hinge of the body uses them."""

JOINT_RANGE: dict[str, float] = {
    **{b: 3.141592653589793 for b in BODY_NAMES[1:]},
    **{b: 4 * 3.141592653589793 for b in ("L_Shoulder", "R_Shoulder", "L_Elbow", "R_Elbow")},
}
"""Symmetric hinge range (rad) per body: +-pi, shoulders and elbows +-4 pi (PHC)."""

ACTION_SCALE: dict[str, float] = {
    **{f"{b}_{ax}": 3.141592653589793 for b in BODY_NAMES[1:] for ax in HINGE_AXES},
    "L_Knee_y": 5.0,  # knee flexion is about the lateral (y) axis in the Z-up body frame
    "R_Knee_y": 5.0,
}
"""PD target = scale * action per hinge (PHC: pi, knee flexion 5)."""

CONTACT_KINDS = ("racket_0", "racket_1", "surface", "net", "floor", "body_0", "body_1")
"""Ball-contact categories, in the fixed order of ``WorldState.ball_contact``'s last axis."""


def dof_names() -> tuple[str, ...]:
    """The 69 hinge names in body order (``L_Hip_x, L_Hip_y, ..., R_Hand_z``)."""
    return tuple(f"{b}_{ax}" for b in BODY_NAMES[1:] for ax in HINGE_AXES)
