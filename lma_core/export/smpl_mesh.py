"""The real SMPL body as a skinned USD mesh, from a model file the user supplies (never shipped).

The mesh is the model shaped with the player's betas, turned into Z-up and placed so its joints
sit on the exported skeleton's bind pose (pelvis at the Rally's rest pelvis position). Skinning
weights are SMPL's own, reordered to body order and cut to the ``MAX_INFLUENCES`` largest per
vertex (renormalised): DCC tools and UsdSkel handle four influences everywhere.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from lma_core.skeleton import smpl
from lma_core.skeleton.smpl_model import SMPLModel, load_smpl_model

MAX_INFLUENCES = 4
"""Skinning influences kept per vertex."""
OFFSET_MISMATCH_WARN = 0.01
"""Warn when the model's joint offsets for these betas differ from the Rally's by more (m)."""

_CACHE: dict[str, SMPLModel] = {}


def smpl_body_mesh(model_path: str | Path, betas: np.ndarray, offsets: np.ndarray) -> dict[str, np.ndarray]:
    """Points, triangles and top-K joint indices/weights of the SMPL mesh in the bind pose.

    ``offsets`` are the Rally player's (row 0 = rest pelvis position); they should be the model's
    own offsets for ``betas`` (the Rally was simulated with that body). If they are not, the
    mesh still follows the skeleton, with proportions off by the mismatch; a warning says so.
    """
    key = str(Path(model_path).resolve())
    model = _CACHE.get(key) or _CACHE.setdefault(key, load_smpl_model(model_path))
    verts = smpl.yup_to_zup(model.shaped_vertices(betas))
    model_off = model.offsets_zup_body(betas)
    mismatch = float(np.abs(model_off[1:] - offsets[1:]).max())
    if mismatch > OFFSET_MISMATCH_WARN:
        warnings.warn(f"{model_path}: the model's joint offsets for these betas differ from the Rally's by "
                      f"up to {mismatch * 100:.1f} cm; the mesh will look slightly out of proportion", stacklevel=2)
    points = verts - model.pelvis_rest_zup(betas) + offsets[0]
    weights = model.weights[:, list(smpl.BODY_TO_SMPL)]
    k = min(MAX_INFLUENCES, weights.shape[1])
    top = np.argsort(-weights, axis=1, kind="stable")[:, :k]
    w = np.take_along_axis(weights, top, axis=1)
    w = w / w.sum(axis=1, keepdims=True)
    faces = model.faces
    return {"points": points, "normals": vertex_normals(points, faces), "counts": np.full(len(faces), 3, np.int32), "indices": faces.reshape(-1).astype(np.int32),
            "joint_indices": top.astype(np.int32), "joint_weights": w}


def vertex_normals(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted smooth vertex normals of a triangle mesh (unit length; +z where undefined)."""
    tri = points[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = np.zeros_like(points)
    for c in range(3):
        np.add.at(n, faces[:, c], face_n)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(length > 1e-12, n / np.maximum(length, 1e-12), np.array([0.0, 0.0, 1.0]))
