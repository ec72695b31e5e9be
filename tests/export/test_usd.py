"""USD export: 0 validation errors, UsdSkel recomputes the Rally's joint positions within 1 mm,
the skinned proxy body follows its bones, and the stage metadata is what consumers expect."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdSkel, UsdValidation

from lma_core.sim.config import BallConfig, RacketConfig, SceneConfig
from lma_core.skeleton.fk import forward_kinematics_np
from tests.rally.synthetic import make_rally

TENNIS = SceneConfig(kind="court", length=23.77, width=8.23, surface_height=0.0, net_height=1.0,
                     net_overhang=0.914, ball=BallConfig(radius=0.032, mass=0.057),
                     racket=RacketConfig(head_radius=0.15, head_distance=0.35))


def validation_errors(stage):
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    return [e for e in ctx.Validate(stage) if e.GetType() == UsdValidation.ValidationErrorType.Error]


def joint_world_positions(stage, player, frames):
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath(f"/Rally/Player{player}"))
    cache.Populate(root, Usd.PrimDefaultPredicate)
    query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(f"/Rally/Player{player}/Skeleton")))
    out = []
    for f in range(frames):
        m = np.array(query.ComputeJointWorldTransforms(UsdGeom.XformCache(Usd.TimeCode(f)), False))
        out.append(m[:, 3, :3])
    return np.array(out)


@pytest.fixture(scope="module")
def rally():
    return make_rally(num_frames=61)


@pytest.mark.parametrize("scene,suffix", [(None, "usd"), (TENNIS, "usda")])
def test_export_validates_with_zero_errors(tmp_path, scene, suffix):
    r = make_rally(num_frames=20, scene=scene, sport="table_tennis" if scene is None else "tennis")
    stage = Usd.Stage.Open(str(r.to_usd(tmp_path / f"r.{suffix}")))
    errors = validation_errors(stage)
    assert errors == [], [e.GetMessage() for e in errors]
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 30.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0, 19)
    assert stage.GetDefaultPrim().GetPath() == "/Rally"
    for k in range(2):
        assert stage.GetPrimAtPath(f"/Rally/Player{k}").IsA(UsdSkel.Root)
        joints = UsdSkel.Skeleton(stage.GetPrimAtPath(f"/Rally/Player{k}/Skeleton")).GetJointsAttr().Get()
        assert joints[2] == "Pelvis/L_Hip/L_Knee" and len(joints) == 24
    assert stage.GetPrimAtPath("/Rally/Scene/Net").IsA(UsdGeom.Mesh)


def test_round_trip_joint_positions_at_30fps(tmp_path, rally):
    stage = Usd.Stage.Open(str(rally.to_usd(tmp_path / "r.usd")))
    for k in range(2):
        got = joint_world_positions(stage, k, rally.num_frames)
        assert np.abs(got - rally.body_pos[:, k]).max() < 1e-3


def test_round_trip_joint_positions_at_24fps(tmp_path, rally):
    stage = Usd.Stage.Open(str(rally.to_usd(tmp_path / "r.usd", fps=24)))
    assert stage.GetTimeCodesPerSecond() == 24.0
    motion = rally.resample(24)
    assert motion.num_frames == 49  # 2 s of motion: 0, 1/24, ..., 48/24
    for k in range(2):
        got = joint_world_positions(stage, k, motion.num_frames)
        want, _ = forward_kinematics_np(motion.local_quat[:, k], motion.root_pos[:, k], rally.offsets[k])
        assert np.abs(got - want).max() < 1e-3
        # every 4th frame at 24 fps is every 5th recorded frame: compare with the Rally itself
        assert np.abs(got[::4] - rally.body_pos[::5, k]).max() < 1e-3


def test_skinned_proxy_follows_its_bones(tmp_path, rally):
    stage = Usd.Stage.Open(str(rally.to_usd(tmp_path / "r.usd")))
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath("/Rally/Player0"))
    cache.Populate(root, Usd.PrimDefaultPredicate)
    query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath("/Rally/Player0/Skeleton")))
    mesh = stage.GetPrimAtPath("/Rally/Player0/Body")
    skin = cache.GetSkinningQuery(mesh)
    rest_pts = np.array(UsdGeom.Mesh(mesh).GetPointsAttr().Get())
    joints = np.array(UsdSkel.BindingAPI(mesh).GetJointIndicesAttr().Get())
    bind = np.array(UsdSkel.Skeleton(stage.GetPrimAtPath("/Rally/Player0/Skeleton")).GetBindTransformsAttr().Get())
    f = 30
    xfs = query.ComputeSkinningTransforms(Usd.TimeCode(f))
    pts = UsdGeom.Mesh(mesh).GetPointsAttr().Get()
    skin.ComputeSkinnedPoints(xfs, pts, Usd.TimeCode(f))
    pts = np.array(pts)
    # independent: a vertex bound to body j moves rigidly with j: R_j (p - bind_j) + body_pos_j
    from tests.rally.synthetic import quat_to_matrix_np
    for j in (0, 13, 23):
        sel = joints == j
        r = quat_to_matrix_np(rally.body_quat[f, 0, j])
        want = (rest_pts[sel] - bind[j, 3, :3]) @ r.T + rally.body_pos[f, 0, j]
        assert np.abs(pts[sel] - want).max() < 1e-3
    assert set(np.unique(joints)) == set(range(24))  # every body owns a collision geom


def test_ball_and_rackets_are_time_sampled(tmp_path, rally):
    stage = Usd.Stage.Open(str(rally.to_usd(tmp_path / "r.usd")))
    cache = UsdGeom.XformCache(Usd.TimeCode(17))
    ball = cache.GetLocalToWorldTransform(stage.GetPrimAtPath("/Rally/Ball")).ExtractTranslation()
    np.testing.assert_allclose(np.array(ball), rally.ball_pos[17], atol=1e-6)
    m = np.array(cache.GetLocalToWorldTransform(stage.GetPrimAtPath("/Rally/Racket1")))
    np.testing.assert_allclose(m[3, :3], rally.racket_pos[17, 1], atol=1e-6)
    from tests.rally.synthetic import quat_to_matrix_np
    np.testing.assert_allclose(m[:3, :3].T, quat_to_matrix_np(rally.racket_quat[17, 1]), atol=1e-5)
