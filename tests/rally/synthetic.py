"""Synthetic Rallies for the format and exporter tests, posed with a slow, obvious numpy FK
(independent of the project's FK) so that the stored world poses are a trustworthy reference."""

from __future__ import annotations

import numpy as np

from lma_core.config.loader import to_dict
from lma_core.rally.format import Events, Rally, Shots
from lma_core.sim.config import SceneConfig
from lma_core.skeleton.smpl import BODY_PARENTS, NEUTRAL_OFFSETS_ZUP_BODY


def quat_to_matrix_np(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of one unit quaternion (w, x, y, z), textbook formula."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat_np(m: np.ndarray) -> np.ndarray:
    """Quaternion (w >= 0) of a rotation matrix via its eigenvector (slow, obviously right)."""
    k = np.array([
        [m[0, 0] - m[1, 1] - m[2, 2], m[1, 0] + m[0, 1], m[2, 0] + m[0, 2], m[2, 1] - m[1, 2]],
        [m[1, 0] + m[0, 1], m[1, 1] - m[0, 0] - m[2, 2], m[2, 1] + m[1, 2], m[0, 2] - m[2, 0]],
        [m[2, 0] + m[0, 2], m[2, 1] + m[1, 2], m[2, 2] - m[0, 0] - m[1, 1], m[1, 0] - m[0, 1]],
        [m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1], m[0, 0] + m[1, 1] + m[2, 2]],
    ]) / 3.0
    vals, vecs = np.linalg.eigh(k)
    x, y, z, w = vecs[:, np.argmax(vals)]
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q


def aa_to_quat_np(aa: np.ndarray) -> np.ndarray:
    """Axis-angle vector -> unit quaternion."""
    a = np.linalg.norm(aa)
    if a < 1e-12:
        return np.array([1.0, 0, 0, 0])
    return np.concatenate(([np.cos(a / 2)], np.sin(a / 2) * aa / a))


def fk_np(root_pos: np.ndarray, local_quat: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World body positions (24, 3) and quats (24, 4) of one pose, joint by joint."""
    rot = [None] * 24
    pos = np.zeros((24, 3))
    for j, p in enumerate(BODY_PARENTS):
        r_local = quat_to_matrix_np(local_quat[j])
        if p < 0:
            rot[j], pos[j] = r_local, root_pos
        else:
            rot[j] = rot[p] @ r_local
            pos[j] = pos[p] + rot[p] @ offsets[j]
    return pos, np.array([matrix_to_quat_np(r) for r in rot])


def make_rally(num_frames: int = 40, seed: int = 0, sport: str = "table_tennis", scene: SceneConfig | None = None) -> Rally:
    """Two players swaying and swinging on either side of the net, a ball flying between them."""
    rng = np.random.default_rng(seed)
    t = np.arange(num_frames) / 30.0
    offsets = np.repeat(NEUTRAL_OFFSETS_ZUP_BODY[None], 2, axis=0).copy()
    offsets[:, 0] = [0.0, 0.0, 0.93]  # pelvis rest position above the floor
    offsets[1, 1:] *= 1.05  # a taller second player: per-player offsets must be honoured
    root_pos = np.zeros((num_frames, 2, 3))
    local = np.zeros((num_frames, 2, 24, 4))
    body_pos = np.zeros((num_frames, 2, 24, 3))
    body_quat = np.zeros((num_frames, 2, 24, 4))
    amp = rng.uniform(0.1, 0.9, size=(2, 24, 3))
    freq = rng.uniform(0.5, 2.0, size=(2, 24, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(2, 24, 3))
    for k in range(2):
        side = -1.0 if k == 0 else 1.0
        yaw = 0.0 if k == 0 else np.pi
        for f in range(num_frames):
            root_pos[f, k] = [side * (2.0 + 0.2 * np.sin(t[f])), 0.3 * np.sin(1.3 * t[f] + k), 0.92]
            for j in range(24):
                aa = amp[k, j] * np.sin(freq[k, j] * 2 * np.pi * t[f] + phase[k, j])
                if j == 0:
                    aa = np.array([0.1 * aa[0], 0.1 * aa[1], 0.0])
                    q = aa_to_quat_np(aa)
                    qz = aa_to_quat_np(np.array([0, 0, yaw + 0.3 * np.sin(t[f])]))
                    q = matrix_to_quat_np(quat_to_matrix_np(qz) @ quat_to_matrix_np(q))
                else:
                    q = aa_to_quat_np(aa)
                local[f, k, j] = q
            body_pos[f, k], body_quat[f, k] = fk_np(root_pos[f, k], local[f, k], offsets[k])
    racket_pos = body_pos[:, :, 23] + np.array([0.0, 0.0, 0.05])
    racket_quat = body_quat[:, :, 23].copy()
    x = np.linspace(-1.2, 1.2, num_frames)
    ball_pos = np.stack((x, 0.1 * x, 0.76 + 0.02 + 0.3 * np.abs(np.sin(np.pi * x / 1.2))), axis=-1)
    ball_quat = np.array([aa_to_quat_np(np.array([0.0, 3.0 * ti, 0.0])) for ti in t])
    events = Events.from_list([
        (2, "hit", 0, ball_pos[2]), (num_frames // 2, "bounce", 1, ball_pos[num_frames // 2]),
        (num_frames - 5, "hit", 1, ball_pos[-5]), (num_frames - 1, "out", 1, ball_pos[-1]),
    ])
    shots = Shots(target=np.array([[0.8, 0.2], [-0.9, -0.3]]), player=np.array([0, 1]),
                  landing=np.array([[0.75, 0.25, 0.78], [np.nan, np.nan, np.nan]]),
                  outcome=np.array(["landed", "fault"]))
    return Rally(root_pos=root_pos, local_quat=local, body_pos=body_pos, body_quat=body_quat,
                 ball_pos=ball_pos, ball_quat=ball_quat, racket_pos=racket_pos, racket_quat=racket_quat,
                 offsets=offsets, betas=np.zeros((2, 10)), events=events, shots=shots,
                 meta={"sport": sport, "mode": "match", "seed": seed, "fps": 30.0, "scene": to_dict(scene or SceneConfig()),
                       "players": [{"name": "synthetic"}, {"name": "synthetic"}]})
