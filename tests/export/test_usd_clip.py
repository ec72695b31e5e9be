"""A motion clip as USD (``lma motion preview --out clip.usd``): validates, and UsdSkel recomputes
the clip's FK joint positions within 1 mm; the command writes it from a motion library."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pxr import Usd
from typer.testing import CliRunner

from lma_core.cli.main import app
from lma_core.export.usd_clip import write_clip_usd
from lma_core.skeleton.fk import forward_kinematics_np, neutral_offsets_zup
from lma_core.skeleton.rotations import axis_angle_to_quat
from tests.export.test_usd import joint_world_positions, validation_errors


def _clip(frames=12, seed=0):
    g = np.random.default_rng(seed)
    aa = torch.from_numpy(g.normal(scale=0.4, size=(frames, 24, 3)))
    quat = axis_angle_to_quat(aa).numpy()
    root = np.c_[np.linspace(0, 1, frames), np.zeros(frames), np.full(frames, 0.94)]
    return quat, root


def test_clip_usd_validates_and_round_trips(tmp_path):
    quat, root = _clip()
    path = write_clip_usd(quat, root, neutral_offsets_zup(), 30.0, tmp_path / "clip.usda")
    stage = Usd.Stage.Open(str(path))
    assert validation_errors(stage) == []
    assert stage.GetEndTimeCode() == 11 and stage.GetTimeCodesPerSecond() == 30
    want, _ = forward_kinematics_np(quat, root)
    got = joint_world_positions(stage, 0, len(quat))
    assert np.abs(got - want).max() < 1e-3


def test_bad_shapes_are_refused(tmp_path):
    quat, root = _clip()
    with pytest.raises(ValueError, match="expected local_quat"):
        write_clip_usd(quat[:, :23], root, neutral_offsets_zup(), 30.0, tmp_path / "x.usd")


def test_motion_preview_writes_usd_from_a_library(tmp_path):
    from lma_core.motion.clip import SmplClip
    from lma_core.motion.library import build_library

    quat, root = _clip(frames=20)
    build_library([SmplClip(name="wave", fps=30.0, local_rot=quat, root_pos=root)]).save(tmp_path / "lib.npz")
    res = CliRunner().invoke(app, ["motion", "preview", str(tmp_path / "lib.npz"), "--out", str(tmp_path / "c.usd")])
    assert res.exit_code == 0, res.output
    stage = Usd.Stage.Open(str(tmp_path / "c.usd"))
    assert validation_errors(stage) == [] and stage.GetEndTimeCode() >= 18
    bad = CliRunner().invoke(app, ["motion", "preview", str(tmp_path / "lib.npz"), "--out", str(tmp_path / "c.gif")])
    assert bad.exit_code == 2 and ".png strip or a .usd" in bad.output
