"""BVH reader: channel orders against scipy's intrinsic Euler angles, offsets, End Sites, and a
clear InputFileError (never a numpy traceback) for every kind of broken file, fuzzed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from lma_core.errors import InputFileError
from lma_core.motion.bvh import read_bvh

SMALL = """HIERARCHY\r
ROOT Hips\r
{\r
\tOFFSET 0 0 0\r
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\r
\tJOINT Leg\r
\t{\r
\t\tOFFSET 1.5 -4 0.25\r
\t\tCHANNELS 3 Yrotation Xrotation Zrotation\r
\t\tEnd Site\r
\t\t{\r
\t\t\tOFFSET 0 -3 0\r
\t\t}\r
\t}\r
\tJOINT Spine\r
\t{\r
\t\tOFFSET 0 2 0\r
\t\tCHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation\r
\t\tEnd Site\r
\t\t{\r
\t\t\tOFFSET 0 2 0\r
\t\t}\r
\t}\r
}\r
MOTION\r
Frames: 2\r
Frame Time: 0.0083333\r
1 2 3 10 20 30 40 50 60 0.1 0.2 0.3 5 6 7\r
-1 -2 -3 -170 80 5 0 0 0 0 0 0 90 0 0\r
"""


def _write(tmp_path: Path, text: str | bytes, name: str = "clip.bvh") -> Path:
    p = tmp_path / name
    p.write_bytes(text.encode() if isinstance(text, str) else text)
    return p


def test_channel_orders_offsets_and_end_sites(tmp_path: Path) -> None:
    m = read_bvh(_write(tmp_path, SMALL))
    assert m.joint_names == ("Hips", "Leg", "Spine") and m.parents == (-1, 0, 0)
    assert m.num_frames == 2 and m.fps == 120.0  # 1/0.0083333 = 120.0005 snaps to 120
    # Each joint's rotation is the product of its channels in the listed order (intrinsic).
    np.testing.assert_allclose(m.local_rot[0, 0], Rotation.from_euler("ZXY", [10, 20, 30], degrees=True).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(m.local_rot[0, 1], Rotation.from_euler("YXZ", [40, 50, 60], degrees=True).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(m.local_rot[1, 0], Rotation.from_euler("ZXY", [-170, 80, 5], degrees=True).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(m.local_rot[1, 2], Rotation.from_euler("x", 90, degrees=True).as_matrix(), atol=1e-12)
    # Position channels add to the offset: root offset 0 + (1, 2, 3); Spine (0, 2, 0) + (0.1, 0.2, 0.3).
    np.testing.assert_allclose(m.local_pos[0, 0], [1, 2, 3])
    np.testing.assert_allclose(m.local_pos[0, 2], [0.1, 2.2, 0.3])
    np.testing.assert_allclose(m.local_pos[:, 1], [[1.5, -4, 0.25]] * 2)
    np.testing.assert_allclose(m.end_sites[1], [0, -3, 0])
    # FK: Leg world position = root pos + R_root @ offset.
    _, pos = m.global_transforms()
    np.testing.assert_allclose(pos[0, 1], [1, 2, 3] + m.local_rot[0, 0] @ [1.5, -4, 0.25], atol=1e-12)


@pytest.mark.parametrize(("mutate", "message"), [
    (lambda s: s.replace("MOTION", "MOTON"), "no MOTION section"),
    (lambda s: s[: s.index("-1 -2 -3")], "only 1 complete frames"),
    (lambda s: s[:-20], "truncated"),
    (lambda s: s.replace("Frames: 2", "Frames: 0"), "zero-length"),
    (lambda s: s.replace("0.0083333", "0"), "absurd Frame Time"),
    (lambda s: s.replace("0.0083333", "1e-9"), "absurd Frame Time"),
    (lambda s: s.replace("0.0083333", "nan"), "absurd Frame Time"),
    (lambda s: s.replace("40 50 60", "40 nan 60"), "NaN or infinite"),
    (lambda s: s.replace("40 50 60", "40 inf 60"), "NaN or infinite"),
    (lambda s: s.replace("40 50 60", "40 5x0 60"), "non-number"),
    (lambda s: s.replace("40 50 60", "40 50 60 70"), "expected 2 x 15"),
    (lambda s: s.replace("JOINT Spine", "JOINT Leg"), "used twice"),
    (lambda s: s.replace("Yrotation Xrotation Zrotation", "Yrotation Wrotation Zrotation"), "bad channels"),
    (lambda s: s.replace("OFFSET 1.5 -4 0.25", "OFFSET 1.5 -4"), "expected a number"),
    (lambda s: s.replace("HIERARCHY", "HIERARCH"), "must start with HIERARCHY"),
    (lambda s: s.replace("\t}\r\n}\r\nMOTION", "\t}\r\nMOTION"), "not closed"),
])
def test_broken_files_name_the_file_and_problem(tmp_path: Path, mutate, message: str) -> None:
    p = _write(tmp_path, mutate(SMALL))
    with pytest.raises(InputFileError, match=message) as e:
        read_bvh(p)
    assert str(p) in str(e.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match="cannot read"):
        read_bvh(tmp_path / "nope.bvh")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_mutated_bvh_parses_or_raises_input_file_error(tmp_path: Path, data) -> None:
    raw = bytearray(SMALL.encode())
    for _ in range(data.draw(st.integers(1, 6))):
        op = data.draw(st.sampled_from(["cut", "flip", "insert", "delete"]))
        i = data.draw(st.integers(0, max(len(raw) - 1, 0)))
        if op == "cut":
            raw = raw[:i]
        elif op == "flip" and raw:
            raw[i] = data.draw(st.integers(0, 255))
        elif op == "insert":
            raw[i:i] = data.draw(st.sampled_from([b" ", b"{", b"}", b"nan", b"1e308", b"-", b"JOINT X", b"\x00", b"CHANNELS 3"]))
        elif raw:
            del raw[i]
    p = _write(tmp_path, bytes(raw), "fuzz.bvh")
    try:
        m = read_bvh(p)
    except InputFileError:
        return
    assert np.all(np.isfinite(m.local_rot)) and np.all(np.isfinite(m.local_pos)) and m.num_frames >= 1


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(raw=st.binary(max_size=400))
def test_fuzz_random_bytes(tmp_path: Path, raw: bytes) -> None:
    p = _write(tmp_path, b"HIERARCHY\n" + raw, "rand.bvh")
    try:
        read_bvh(p)
    except InputFileError:
        pass
