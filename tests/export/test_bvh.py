"""BVH export re-read by an independent parser: joint positions must match the Rally's."""

from __future__ import annotations

import numpy as np
import pytest

from lma_core.export.bvh import matrix_to_zxy_degrees
from lma_core.skeleton.smpl import BODY_NAMES, zup_to_yup
from tests.rally.synthetic import make_rally


def _rot(axis: str, deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return {"X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def parse_bvh(text: str):
    """Names, parents, offsets, channel lists, frame time and frame values of a BVH document."""
    tokens = text.split()
    names, parents, offsets, channels, stack = [], [], [], [], []
    i = 0
    end_site = False
    while tokens[i] != "MOTION":
        tok = tokens[i]
        if tok in ("ROOT", "JOINT"):
            names.append(tokens[i + 1])
            parents.append(stack[-1] if stack else -1)
            i += 2
        elif tok == "End":
            end_site = True
            i += 2
        elif tok == "{":
            stack.append(-2 if end_site else len(names) - 1)
            i += 1
        elif tok == "}":
            popped = stack.pop()
            end_site = False if popped == -2 else end_site
            i += 1
        elif tok == "OFFSET":
            if not end_site:
                offsets.append([float(v) for v in tokens[i + 1:i + 4]])
            i += 4
        elif tok == "CHANNELS":
            n = int(tokens[i + 1])
            channels.append(tokens[i + 2:i + 2 + n])
            i += 2 + n
        else:
            i += 1
    n_frames = int(tokens[i + 2])
    frame_time = float(tokens[i + 5])
    values = np.array([float(v) for v in tokens[i + 6:]]).reshape(n_frames, -1)
    return names, parents, np.array(offsets), channels, frame_time, values


def positions_from_bvh(parents, offsets, channels, row):
    """World joint positions of one frame: parent @ T(offset) @ channel rotations in listed order."""
    world = []
    col = 0
    for j, chans in enumerate(channels):
        t = np.eye(4)
        t[:3, 3] = offsets[j]
        for ch in chans:
            v = row[col]
            col += 1
            m = np.eye(4)
            if ch.endswith("position"):
                m[{"X": 0, "Y": 1, "Z": 2}[ch[0]], 3] = v
            else:
                m[:3, :3] = _rot(ch[0], v)
            t = t @ m
        world.append(t if parents[j] < 0 else world[parents[j]] @ t)
    return np.array([w[:3, 3] for w in world])


@pytest.mark.parametrize("fps", [30.0, 60.0])
def test_bvh_reread_matches_rally_joint_positions(tmp_path, fps):
    rally = make_rally(num_frames=31)
    paths = rally.to_bvh(tmp_path, fps=fps)
    assert [p.name for p in paths] == ["player0.bvh", "player1.bvh"]
    for k, path in enumerate(paths):
        names, parents, offsets, channels, frame_time, values = parse_bvh(path.read_text())
        assert names == list(BODY_NAMES)
        assert frame_time == pytest.approx(1.0 / fps)
        step = int(round(fps / 30.0))
        assert values.shape[0] == (rally.num_frames - 1) * step + 1
        for f in range(rally.num_frames):  # frames shared by both grids: exact reference
            got = positions_from_bvh(parents, offsets, channels, values[f * step])
            want = zup_to_yup(rally.body_pos[f, k])
            np.testing.assert_allclose(got, want, atol=1e-5)


def test_zxy_decomposition_round_trips_and_stays_continuous():
    rng = np.random.default_rng(1)
    for ang in rng.uniform(-170, 170, size=(50, 3)):
        ang[1] = np.clip(ang[1], -85, 85)
        m = _rot("Z", ang[0]) @ _rot("X", ang[1]) @ _rot("Y", ang[2])
        np.testing.assert_allclose(matrix_to_zxy_degrees(m), ang, atol=1e-8)


def test_bvh_angles_do_not_jump_by_a_full_turn(tmp_path):
    rally = make_rally(num_frames=60)
    text = rally.to_bvh(tmp_path)[1].read_text()  # player 1 faces -x: root yaw near 180 degrees
    values = parse_bvh(text)[5]
    assert np.abs(np.diff(values[:, 3:], axis=0)).max() < 90.0
