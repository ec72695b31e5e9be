"""USD export with a user's SMPL model: the skinned mesh UsdSkel computes equals the model's own
linear blend skinning (lma_core.skeleton.smpl_model.SMPLModel.skin) of the same pose."""

from __future__ import annotations

import dataclasses

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel

from lma_core.skeleton.smpl_model import load_smpl_model
from tests.export.test_usd import validation_errors
from tests.rally.synthetic import make_rally
from tests.skeleton.synthetic_smpl import build_arrays, write_npz


def test_smpl_mesh_export_matches_model_skinning(tmp_path):
    model_path = write_npz(build_arrays(seed=3), tmp_path / "SMPL_TEST.npz")
    model = load_smpl_model(model_path)
    betas = np.linspace(-1, 1, 10)
    off = model.offsets_zup_body(betas)
    off[0] = (0.0, 0.0, 0.93)
    r = make_rally(num_frames=12)
    r = dataclasses.replace(r, offsets=np.stack([off, off]), betas=np.stack([betas, betas]))
    stage = Usd.Stage.Open(str(r.to_usd(tmp_path / "r.usd", smpl_model=model_path)))
    assert validation_errors(stage) == []
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(stage.GetPrimAtPath("/Rally/Player1")), Usd.PrimDefaultPredicate)
    query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath("/Rally/Player1/Skeleton")))
    mesh = stage.GetPrimAtPath("/Rally/Player1/Body")
    assert len(UsdGeom.Mesh(mesh).GetPointsAttr().Get()) == model.num_vertices
    skin = cache.GetSkinningQuery(mesh)
    for f in (0, 7):
        pts = UsdGeom.Mesh(mesh).GetPointsAttr().Get()
        skin.ComputeSkinnedPoints(query.ComputeSkinningTransforms(Usd.TimeCode(f)), pts, Usd.TimeCode(f))
        want = model.skin(betas, r.local_quat[f, 1], r.root_pos[f, 1])
        assert np.abs(np.array(pts) - want).max() < 1e-3
