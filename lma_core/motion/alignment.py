"""Per-joint rest alignment between a source skeleton and SMPL: the constant A_j of retargeting.

``G_smpl_j(t) = C Gs_j(t) A_j`` (see :mod:`lma_core.motion.retarget`). In the source's rest pose
the SMPL joint frame that lays SMPL's bone j -> child along the source's bone, twisted so that a
body axis (forward, left or up: the one most perpendicular to the bone) stays put, is ``X_j``;
``A_j = R0_j^T X_j``. Feet are aligned by the sole instead of by a bone: a flat source foot
should give a flat SMPL foot even though the two rigs put ankle and toe joints differently.

When the rest pose is no pose (Character Creator exports: every bone along its parent's +Y),
the bone direction (in the joint's own frame, which the rest pose still gets right) fixes A_j up
to a twist, and the twist is the one that makes the SMPL local rotation smallest on average over
the clip; feet take "flat" from frames where a foot stands still on the floor.
"""

from __future__ import annotations

import math

import numpy as np

from lma_core.errors import InputFileError
from lma_core.motion.source import SourceMotion
from lma_core.skeleton import fk, smpl

SMPL_INDEX = {n: i for i, n in enumerate(smpl.SMPL_JOINTS)}
SMPL_PARENTS = smpl.SMPL_PARENTS
SMPL_OFFSETS_ZUP = smpl.yup_to_zup(smpl.NEUTRAL_OFFSETS_YUP_SMPL)
SMPL_REST = fk.rest_joint_positions(SMPL_OFFSETS_ZUP, order="smpl")

PRIMARY_CHILD = {
    "pelvis": "spine1", "spine1": "spine2", "spine2": "spine3", "spine3": "neck", "neck": "head",
    **{f"{s}_{a}": f"{s}_{b}" for s in ("left", "right") for a, b in
       (("hip", "knee"), ("knee", "ankle"), ("ankle", "foot"), ("collar", "shoulder"),
        ("shoulder", "elbow"), ("elbow", "wrist"), ("wrist", "hand"))},
}
"""The child whose bone a joint's rotation is aligned by."""

LEG_SPINE = ("left_hip", "right_hip", "left_knee", "right_knee", "spine1", "spine2", "spine3")
"""Bones every humanoid rest pose agrees on (legs down, spine up): they tell a usable rest pose."""

FEET = ("left_ankle", "left_foot", "right_ankle", "right_foot")
UPPER = ("neck", "spine3", "head", "spine2", "spine1")
"""Candidates, in order of preference, for the joint that gives the body's up axis."""


def unit(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """v / |v| along the last axis (zero vectors stay near zero)."""
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def axis_rot(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(N,) angles about one unit axis -> (N, 3, 3) rotation matrices (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def two_vec(a: np.ndarray, b: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rotation R with R a = b that maps s (made orthogonal to a) to s made orthogonal to b."""
    sa = unit(s - (s @ a) * a)
    sb = unit(s - (s @ b) * b)
    fa = np.stack([a, sa, np.cross(a, sa)], axis=1)
    fb = np.stack([b, sb, np.cross(b, sb)], axis=1)
    return fb @ fa.T


def frame_from(fwd: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Columns (forward, left, up) from a forward hint and an up vector (forward made horizontal)."""
    up = unit(up)
    f = unit(fwd - (fwd @ up) * up)
    return np.stack([f, np.cross(up, f), up], axis=1)


def min_rot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit a to unit b; at 180 degrees any perpendicular axis."""
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-9:
        axis = unit(np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))]))
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def rot_angles(r: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) of each (..., 3, 3) matrix."""
    return np.arccos(np.clip((np.trace(r, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0))


def body_frame(pos: dict[str, np.ndarray], top: str, path: str, up: np.ndarray | None = None) -> np.ndarray:
    """Columns forward, left, up of a skeleton from its hips and ``up`` (default: pelvis -> ``top``)."""
    lat = pos["left_hip"] - pos["right_hip"]
    up = pos[top] - pos["pelvis"] if up is None else up
    if np.linalg.norm(lat) < 1e-9 or np.linalg.norm(up) < 1e-9:
        raise InputFileError(path, "rest pose has coincident hips, or upper body on the pelvis: no body axes")
    lat = unit(lat)
    up = unit(up - (up @ lat) * lat)
    return np.stack([np.cross(lat, up), lat, up], axis=1)


def leg_length(pos: dict[str, np.ndarray]) -> float:
    """Mean hip -> knee -> ankle length of the two legs."""
    return 0.5 * sum(np.linalg.norm(pos[f"{s}_knee"] - pos[f"{s}_hip"]) + np.linalg.norm(pos[f"{s}_ankle"] - pos[f"{s}_knee"])
                     for s in ("left", "right"))


def _smpl_dir(j: str) -> np.ndarray:
    """SMPL rest direction of joint j's bone (leaves: toes forward, head up, hands along the arm)."""
    c = PRIMARY_CHILD.get(j)
    if c is not None:
        return unit(SMPL_REST[SMPL_INDEX[c]] - SMPL_REST[SMPL_INDEX[j]])
    if j.endswith("_foot"):
        return np.array([1.0, 0.0, 0.0])
    if j == "head":
        return np.array([0.0, 0.0, 1.0])
    return unit(SMPL_OFFSETS_ZUP[SMPL_INDEX[j]])


class RestAligner:
    """Computes A_j for one clip. ``S``: SMPL joint name -> source joint index."""

    def __init__(self, src: SourceMotion, S: dict[str, int], Gs: np.ndarray, Ps: np.ndarray,
                 C: np.ndarray, scale: float, cfg):
        self.src, self.S, self.Gs, self.Ps, self.C, self.scale, self.cfg = src, S, Gs, Ps, C, scale, cfg
        self.R0, self.P0 = src.rest_transforms()
        self.top = next(u for u in UPPER if u in S)
        self.tiny = 0.02 * leg_length({k: self.P0[v] for k, v in S.items()})
        self.warnings: list[str] = []
        self.meta: dict = {}

    def mapped_ancestor(self, j: str) -> str:
        """Nearest SMPL ancestor of j that the map names (the pelvis always is)."""
        a = SMPL_PARENTS[SMPL_INDEX[j]]
        while smpl.SMPL_JOINTS[a] not in self.S:
            a = SMPL_PARENTS[a]
        return smpl.SMPL_JOINTS[a]

    def _bone_local(self, j: str) -> np.ndarray | None:
        """Direction of joint j's bone in the source joint's own frame (rest pose), or None.

        The bone ends at the first mapped joint down SMPL's chain that is not on top of j; leaves
        use their End Site or the mean of their children (a CC toe's five toes).
        """
        i = self.S[j]
        c = PRIMARY_CHILD.get(j)
        while c is not None:
            if c in self.S and np.linalg.norm(self.P0[self.S[c]] - self.P0[i]) > self.tiny:
                return unit(self.R0[i].T @ (self.P0[self.S[c]] - self.P0[i]))
            c = PRIMARY_CHILD.get(c)
        kids = [k for k, p in enumerate(self.src.parents) if p == i and np.linalg.norm(self.src.offsets[k]) > self.tiny]
        if kids:
            local = np.mean([self.src.offsets[k] for k in kids], axis=0)
        elif i in self.src.end_sites:
            local = self.src.end_sites[i]
        else:
            return None
        return unit(local) if np.linalg.norm(local) > self.tiny else None

    def align(self) -> dict[str, np.ndarray]:
        """A_j (source joint frame <- SMPL joint frame) for every mapped joint."""
        P0 = {j: self.P0[i] for j, i in self.S.items()}
        smpl_rest = {j: SMPL_REST[SMPL_INDEX[j]] for j in smpl.SMPL_JOINTS}
        # Both rest poses stand upright in their worlds: compare them in upright body frames (the
        # spines' own tilt differs between rigs). A rest pose lying in its file's world falls
        # back to the pelvis -> upper body line as "up" on both sides.
        world_up = self.C.T @ np.array([0.0, 0.0, 1.0])
        spine_up = unit(P0[self.top] - P0["pelvis"])
        upright = float(spine_up @ world_up) > math.cos(math.radians(self.cfg.upright_rest_deg))
        K_src = body_frame(P0, self.top, self.src.path, up=world_up if upright else None)
        K_smpl = body_frame(smpl_rest, self.top, "SMPL", up=np.array([0.0, 0.0, 1.0]) if upright else None)
        self.K_src = K_src
        X: dict[str, np.ndarray] = {"pelvis": K_src @ K_smpl.T}
        deviation = 0.0
        self.bone: dict[str, np.ndarray] = {}
        for j in smpl.SMPL_JOINTS[1:]:
            if j not in self.S:
                continue
            d_local = self._bone_local(j)
            if d_local is None:  # nothing to align by: stay rigid with the nearest mapped ancestor
                X[j] = X[self.mapped_ancestor(j)]
                continue
            self.bone[j] = d_local
            a, b = K_smpl.T @ _smpl_dir(j), unit(K_src.T @ self.R0[self.S[j]] @ d_local)
            if j in LEG_SPINE:
                deviation = max(deviation, math.degrees(math.acos(float(np.clip(a @ b, -1, 1)))))
            basis = np.eye(3)
            s = basis[int(np.argmax([min(np.linalg.norm(np.cross(a, e)), np.linalg.norm(np.cross(b, e))) for e in basis]))]
            X[j] = K_src @ two_vec(a, b, s) @ K_smpl.T
        A = {j: self.R0[self.S[j]].T @ X[j] for j in X}
        self.meta["rest_deviation_deg"] = round(deviation, 1)
        use_rest = deviation <= self.cfg.rest_tolerance_deg
        self.meta["rest_alignment"] = "rest_pose" if use_rest else "motion"
        self.K_smpl = K_smpl
        if not use_rest:
            self.warnings.append(f"rest pose is not a T-pose (legs/spine {deviation:.0f} deg off SMPL's): "
                                 "pelvis and bone twists estimated from the motion")
            A["pelvis"] = self._root_from_motion()
            A = self._refine_twists(A)
        self._align_feet(A, use_rest)
        return A

    def _root_from_motion(self) -> np.ndarray:
        """Pelvis alignment from the hips and lower spine seen in the pelvis's own frame, over the clip.

        Those joints hang (nearly) rigidly off the pelvis, so their mean direction in its frame is
        what the rest pose would have told, even when the rest pose is no pose.
        """
        i = self.S["pelvis"]
        up_joint = next((u for u in UPPER[::-1] if u in self.S and
                         np.linalg.norm(self.P0[self.S[u]] - self.P0[i]) > self.tiny), self.top)
        Gt = np.swapaxes(self.Gs[:, i], -1, -2)

        def local_mean(a: str) -> np.ndarray:
            return np.einsum("fab,fb->a", Gt, self.Ps[:, self.S[a]] - self.Ps[:, i]) / len(Gt)

        K_local = body_frame({"left_hip": local_mean("left_hip"), "right_hip": local_mean("right_hip"),
                              "pelvis": np.zeros(3), up_joint: local_mean(up_joint)}, up_joint, self.src.path)
        K_smpl = body_frame({j: SMPL_REST[SMPL_INDEX[j]] for j in smpl.SMPL_JOINTS}, up_joint, "SMPL")
        return K_local @ K_smpl.T

    def _refine_twists(self, A: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Each bone's twist: the one making its SMPL local rotation smallest on average (parents first)."""
        n = len(self.Gs)
        idx = np.unique(np.linspace(0, n - 1, min(self.cfg.twist_frames, n)).astype(int))
        G = self.Gs[idx]
        coarse = np.linspace(-math.pi, math.pi, self.cfg.twist_steps, endpoint=False)
        step = 2 * math.pi / self.cfg.twist_steps
        fine = np.linspace(-step, step, 21)
        for j in smpl.SMPL_JOINTS[1:]:
            if j not in self.bone:
                continue
            i, pa, d_smpl = self.S[j], self.mapped_ancestor(j), _smpl_dir(j)
            d_local = self.bone[j]
            c = PRIMARY_CHILD.get(j)
            if c in self.S:  # joints between j and c may move: average the bone over the clip
                d_local = unit(np.einsum("fba,fb->a", G[:, i], unit(self.Ps[idx, self.S[c]] - self.Ps[idx, i])))
            A0 = min_rot(unit(A[j] @ d_smpl), d_local) @ A[j]
            base = A[pa].T @ np.swapaxes(G[:, self.S[pa]], -1, -2) @ G[:, i] @ A0  # (f, 3, 3) local at twist 0

            def best(thetas: np.ndarray) -> float:
                cost = rot_angles(base[None] @ axis_rot(d_smpl, thetas)[:, None]).mean(axis=1)
                return float(thetas[int(np.argmin(cost))])

            theta = best(best(coarse) + fine)  # coarse grid, then a fine one around its best
            A[j] = A0 @ axis_rot(d_smpl, np.array([theta]))[0]
        return A

    def flat_foot_frames(self, side: str) -> np.ndarray:
        """Frames where the ankle and toe of one foot both stand still near their lowest height."""
        js = [self.S[j] for j in (f"{side}_ankle", f"{side}_foot") if j in self.S]
        p = self.scale * (self.Ps[:, js] @ self.C.T)  # (F, k, 3) metres, Z-up
        if len(p) < 3:
            return np.zeros(0, dtype=int)
        speed = np.linalg.norm(np.gradient(p, axis=0), axis=-1) * self.src.fps
        low = p[..., 2] - np.percentile(p[..., 2], self.cfg.floor.percentile, axis=0)
        ok = np.all((speed < self.cfg.floor.contact_speed) & (low < self.cfg.floor.contact_height), axis=1)
        return np.flatnonzero(ok)

    def _align_feet(self, A: dict[str, np.ndarray], use_rest: bool) -> None:
        """Ankles and toes: SMPL's sole flat whenever the source foot is flat, pointing the same way.

        "Flat" is the rest pose's body up on both skeletons (a usable rest pose stands on flat feet)
        or, without one, the mean world up seen from the source foot over the frames where it
        stands still on the floor, against the world up of SMPL's rest.
        """
        n_flat = {}
        for side in ("left", "right"):
            frames = None if use_rest else self.flat_foot_frames(side)
            n_flat[side] = None if frames is None else len(frames)
            if frames is not None and len(frames) == 0:
                self.warnings.append(f"{side} foot never stands still: its sole alignment is approximate")
                continue
            for j in (f"{side}_ankle", f"{side}_foot"):
                if j not in self.S or j not in self.bone:
                    continue
                i = self.S[j]
                if use_rest:
                    up_local = self.R0[i].T @ self.K_src[:, 2]
                else:
                    up_local = unit(np.einsum("fba,b->a", self.C @ self.Gs[frames, i], np.array([0.0, 0.0, 1.0])))
                fwd_local = self.bone[j]
                if np.linalg.norm(np.cross(fwd_local, up_local)) < 0.2:  # bone points up or down: no heading
                    continue
                up_smpl = self.K_smpl[:, 2] if use_rest else np.array([0.0, 0.0, 1.0])
                A[j] = frame_from(fwd_local, up_local) @ frame_from(_smpl_dir(j), up_smpl).T
        self.meta["flat_foot_frames"] = n_flat
