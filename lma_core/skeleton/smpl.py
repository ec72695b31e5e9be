"""The SMPL 24-joint tree in every naming convention the project meets, and the mean shape.

Two orders matter:
- SMPL order (AMASS pose vectors, SMPL model files): index i of ``SMPL_JOINTS``.
- Body order (PHC/PULSE/MuJoCo, depth-first): index i of ``BODY_NAMES``. Every array in the
  simulator, the observations and the Rally file uses body order.

Offsets are child-minus-parent joint positions of the neutral mean shape (beta = 0) in SMPL's
own Y-up axes (+Y up, +Z forward, +X the body's left), in metres (REFERENCE.md §2).
"""

from __future__ import annotations

import numpy as np

NUM_JOINTS = 24

SMPL_JOINTS: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hand", "right_hand",
)
"""SMPL's joint order (AMASS pose vector = 3 axis-angle values per joint in this order)."""

SMPL_PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
)
"""Parent index of each joint in SMPL order (-1 for the root)."""

BODY_NAMES: tuple[str, ...] = (
    "Pelvis", "L_Hip", "L_Knee", "L_Ankle", "L_Toe", "R_Hip", "R_Knee", "R_Ankle", "R_Toe",
    "Torso", "Spine", "Chest", "Neck", "Head", "L_Thorax", "L_Shoulder", "L_Elbow", "L_Wrist",
    "L_Hand", "R_Thorax", "R_Shoulder", "R_Elbow", "R_Wrist", "R_Hand",
)
"""PHC/PULSE/MuJoCo body order (depth first); the order of every simulated array."""

_BODY_TO_SMPL_NAME = {
    "Pelvis": "pelvis", "L_Hip": "left_hip", "L_Knee": "left_knee", "L_Ankle": "left_ankle",
    "L_Toe": "left_foot", "R_Hip": "right_hip", "R_Knee": "right_knee", "R_Ankle": "right_ankle",
    "R_Toe": "right_foot", "Torso": "spine1", "Spine": "spine2", "Chest": "spine3", "Neck": "neck",
    "Head": "head", "L_Thorax": "left_collar", "L_Shoulder": "left_shoulder",
    "L_Elbow": "left_elbow", "L_Wrist": "left_wrist", "L_Hand": "left_hand",
    "R_Thorax": "right_collar", "R_Shoulder": "right_shoulder", "R_Elbow": "right_elbow",
    "R_Wrist": "right_wrist", "R_Hand": "right_hand",
}

BODY_TO_SMPL: tuple[int, ...] = tuple(SMPL_JOINTS.index(_BODY_TO_SMPL_NAME[b]) for b in BODY_NAMES)
"""``smpl_array[BODY_TO_SMPL]`` reorders an SMPL-order array into body order."""

SMPL_TO_BODY: tuple[int, ...] = tuple(int(i) for i in np.argsort(BODY_TO_SMPL))
"""``body_array[SMPL_TO_BODY]`` reorders a body-order array into SMPL order."""

BODY_PARENTS: tuple[int, ...] = tuple(
    -1 if SMPL_PARENTS[s] < 0 else SMPL_TO_BODY[SMPL_PARENTS[s]] for s in BODY_TO_SMPL
)
"""Parent index of each body in body order (-1 for the pelvis)."""

SMPL_FBX_NAMES: tuple[str, ...] = (
    "Pelvis", "L_Hip", "R_Hip", "Spine1", "L_Knee", "R_Knee", "Spine2", "L_Ankle", "R_Ankle",
    "Spine3", "L_Foot", "R_Foot", "Neck", "L_Collar", "R_Collar", "Head", "L_Shoulder",
    "R_Shoulder", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist", "L_Hand", "R_Hand",
)
"""Official SMPL FBX bone names in SMPL order (files prefix them with ``m_avg_`` or ``f_avg_``)."""

NEUTRAL_PELVIS_REST_YUP = np.array([-0.0018, -0.2233, 0.0282])
"""Rest position of the pelvis joint of the neutral mean shape, SMPL Y-up, metres."""

NEUTRAL_OFFSETS_YUP_SMPL = np.array([
    [0.0, 0.0, 0.0],            # pelvis (root: see NEUTRAL_PELVIS_REST_YUP)
    [0.0695, -0.0914, -0.0068],  # left_hip
    [-0.0677, -0.0905, -0.0043],  # right_hip
    [-0.0025, 0.1090, -0.0267],  # spine1
    [0.0343, -0.3752, -0.0045],  # left_knee
    [-0.0383, -0.3826, -0.0089],  # right_knee
    [0.0055, 0.1352, 0.0011],    # spine2
    [-0.0136, -0.3980, -0.0437],  # left_ankle
    [0.0158, -0.3984, -0.0423],  # right_ankle
    [0.0015, 0.0529, 0.0254],    # spine3
    [0.0264, -0.0558, 0.1193],   # left_foot
    [-0.0254, -0.0481, 0.1233],  # right_foot
    [-0.0028, 0.2139, -0.0429],  # neck
    [0.0788, 0.1217, -0.0341],   # left_collar
    [-0.0818, 0.1188, -0.0386],  # right_collar
    [0.0052, 0.0650, 0.0513],    # head
    [0.0910, 0.0305, -0.0089],   # left_shoulder
    [-0.0960, 0.0326, -0.0091],  # right_shoulder
    [0.2596, -0.0128, -0.0275],  # left_elbow
    [-0.2537, -0.0133, -0.0214],  # right_elbow
    [0.2492, 0.0090, -0.0012],   # left_wrist
    [-0.2553, 0.0078, -0.0056],  # right_wrist
    [0.0840, -0.0082, -0.0149],  # left_hand
    [-0.0846, -0.0061, -0.0103],  # right_hand
])
"""Child-minus-parent offsets of the neutral mean shape, SMPL order, SMPL Y-up, metres."""


def yup_to_zup(v: np.ndarray) -> np.ndarray:
    """SMPL Y-up (x left, y up, z forward) -> simulation Z-up (x forward, y left, z up): (x,y,z)->(z,x,y)."""
    v = np.asarray(v)
    return v[..., [2, 0, 1]]


def zup_to_yup(v: np.ndarray) -> np.ndarray:
    """Inverse of :func:`yup_to_zup`: (x,y,z) -> (y,z,x)."""
    v = np.asarray(v)
    return v[..., [1, 2, 0]]


NEUTRAL_OFFSETS_ZUP_BODY = yup_to_zup(NEUTRAL_OFFSETS_YUP_SMPL)[list(BODY_TO_SMPL)]
"""Neutral offsets in the simulation's Z-up axes, body order: what the humanoid builder uses."""
