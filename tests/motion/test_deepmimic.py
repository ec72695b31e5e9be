"""DeepMimic reader on hand-made files: zero pose = the URDF skeleton x 0.25, knee hinge sign,
irregular frame durations, and clear errors for broken files (fuzzed)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lma_core.errors import InputFileError
from lma_core.motion.deepmimic import FRAME_WIDTH, read_deepmimic


def _frame(dt=1 / 30, knee=0.0, root_y=0.85) -> list[float]:
    ident = [1.0, 0.0, 0.0, 0.0]
    f = [dt, 0.0, root_y, 0.0, *ident, *ident, *ident]  # root pos, root, chest, neck
    for _side in range(2):
        f += [*ident, knee, *ident, *ident, 0.0]  # hip, knee, ankle, shoulder, elbow
    assert len(f) == FRAME_WIDTH
    return f


def _write(tmp_path: Path, frames, name="humanoid3d_test.txt") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps({"Loop": "wrap", "Frames": frames}))
    return p


def test_zero_pose_is_the_scaled_urdf_and_knee_hinge(tmp_path: Path) -> None:
    m = read_deepmimic(_write(tmp_path, [_frame(), _frame(knee=-0.5)]))
    assert m.name == "test" and m.fps == 30.0 and m.up_axis == "+y"
    _, pos = m.global_transforms()
    j = m.index
    # URDF: right hip (0, 0, 0.339548), knee (0, -1.686184, 0), ankle (0, -1.63948, 0), x 0.25.
    np.testing.assert_allclose(pos[0, j("right_hip")], [0, 0.85, 0.084887], atol=1e-6)
    np.testing.assert_allclose(pos[0, j("right_ankle")], [0, 0.85 - 0.25 * (1.686184 + 1.63948), 0.084887], atol=1e-6)
    # Knee -0.5 rad about its z axis: the shin swings back (toward -x), as knees bend.
    shin = pos[1, j("right_ankle")] - pos[1, j("right_knee")]
    np.testing.assert_allclose(shin, 0.25 * 1.63948 * np.array([-np.sin(0.5), -np.cos(0.5), 0]), atol=1e-6)


def test_irregular_durations_are_resampled(tmp_path: Path) -> None:
    frames = [_frame(dt=1 / 60, root_y=0.8 + 0.01 * k) for k in range(5)]
    frames[1][0] = 2 / 60  # frame 1 lasts two: the next keyframe comes 2/60 s later
    m = read_deepmimic(_write(tmp_path, frames))
    assert m.fps == 60.0 and m.num_frames == 6 and "resampled" in m.warnings[0]
    # keyframes at 0, 1/60, 3/60, 4/60, 5/60 s; the uniform frame at 2/60 lies halfway between 1 and 2.
    np.testing.assert_allclose(m.local_pos[:, 0, 1], [0.8, 0.81, 0.815, 0.82, 0.83, 0.84], atol=1e-9)


@pytest.mark.parametrize(("text", "message"), [
    ("{", "invalid JSON"),
    ('{"Loop": "wrap"}', "no 'Frames'"),
    ('{"Frames": []}', "zero-length"),
    (json.dumps({"Frames": [[0.03] * 43]}), "43 values"),
    (json.dumps({"Frames": [_frame(dt=0.0)] * 2}), "absurd frame duration"),
    (json.dumps({"Frames": [_frame()[:4] + ["x"] + _frame()[5:]]}), "not numbers"),
    (json.dumps({"Frames": [_frame()[:4] + [0, 0, 0, 0] + _frame()[8:]]}), "root has a zero quaternion"),
    (json.dumps({"Frames": [_frame()[:8] + [0, 0, 0, 0] + _frame()[12:]]}), "chest has a zero quaternion"),
    ('{"Frames": [[NaN' + ", 0" * 43 + "]]}", "NaN or infinite"),
])
def test_broken_files(tmp_path: Path, text: str, message) -> None:
    p = tmp_path / "humanoid3d_bad.txt"
    p.write_text(text)
    with pytest.raises(InputFileError, match=message):
        read_deepmimic(p)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz(tmp_path: Path, data) -> None:
    raw = bytearray(json.dumps({"Loop": "none", "Frames": [_frame(), _frame(knee=-1)]}).encode())
    for _ in range(data.draw(st.integers(1, 5))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.sampled_from(list(b"0123456789.,-[]{}\"eE ")))
    p = tmp_path / "humanoid3d_fuzz.txt"
    p.write_bytes(bytes(raw))
    try:
        m = read_deepmimic(p)
    except InputFileError:
        return
    assert np.all(np.isfinite(m.local_rot)) and np.all(np.isfinite(m.local_pos))
