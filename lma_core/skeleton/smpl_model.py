"""A user's SMPL model file: body shape from betas, joint offsets for the humanoid, skinned meshes.

SMPL model files are licensed per user, so the project never ships one; it reads whatever the
user points it at: the original Python-2 ``.pkl`` (through :mod:`safe_pickle`, never plain
pickle) or an ``.npz`` with the same keys. Shapes follow SMPL: Y-up, SMPL joint order. The
methods that feed the simulator and exporters convert to Z-up and body order.

Skinning is plain linear blend skinning without pose blend shapes (``posedirs`` is loaded and
validated but not applied): it matches what UsdSkel and Blender's armature modifier compute from
the exported skeleton, so the mesh a user sees in the DCC tool and ours agree.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
import torch

from lma_core.errors import InputFileError
from lma_core.npz_limits import check_npz_size
from lma_core.skeleton import smpl
from lma_core.skeleton.fk import forward_kinematics
from lma_core.skeleton.rotations import quat_to_matrix
from lma_core.skeleton.safe_pickle import safe_load

_REQUIRED = ("v_template", "shapedirs", "J_regressor", "weights", "kintree_table", "f")

WEIGHT_SUM_TOL = 1e-3
"""Per-vertex skinning weights must be >= -tol and sum to 1 within tol (SMPL's do, to ~1e-7)."""

SKIN_CHUNK_FRAMES = 64
"""Frames skinned per batch: bounds the (frames, V, 3, 4) blend-matrix temporary (~13 MB/frame at V=6890)."""


@dataclass(frozen=True, eq=False)
class SMPLModel:
    """The arrays of one SMPL model file, validated; Y-up, SMPL joint order, float64."""

    path: Path
    """Where the model was read from (named in error messages)."""
    v_template: np.ndarray
    """Mean-shape rest vertices, (V, 3)."""
    shapedirs: np.ndarray
    """Shape blend shapes, (V, 3, B): vertices = v_template + shapedirs @ betas."""
    J_regressor: np.ndarray | sp.csr_matrix
    """Joint regressor, (24, V), dense or sparse: joints = J_regressor @ vertices."""
    weights: np.ndarray
    """Skinning weights, (V, 24), SMPL order, rows summing to 1."""
    kintree_table: np.ndarray
    """(2, 24): row 0 parents, row 1 joint ids; must be SMPL's standard tree."""
    faces: np.ndarray
    """Triangles, (F, 3) int64 vertex indices."""
    posedirs: np.ndarray | None = None
    """Pose blend shapes, (V, 3, P), if the file has them; not applied by :meth:`skin`."""

    @property
    def num_vertices(self) -> int:
        """V."""
        return int(self.v_template.shape[0])

    @property
    def num_betas(self) -> int:
        """How many shape coefficients the file supports (10 for most SMPL releases, up to 300)."""
        return int(self.shapedirs.shape[2])

    def shaped_vertices(self, betas: np.ndarray | None = None) -> np.ndarray:
        """Rest vertices (V, 3) of the body with shape ``betas`` (missing trailing betas = 0)."""
        return self.v_template + self.shapedirs @ self._betas(betas)

    def joints(self, betas: np.ndarray | None = None) -> np.ndarray:
        """Rest joint positions (24, 3), SMPL Y-up and order: J_regressor @ shaped vertices."""
        return np.asarray(self.J_regressor @ self.shaped_vertices(betas), dtype=np.float64)

    def offsets_yup_smpl(self, betas: np.ndarray | None = None) -> np.ndarray:
        """Child-minus-parent joint offsets (24, 3), SMPL Y-up and order; row 0 is zero."""
        j = self.joints(betas)
        parents = np.array(smpl.SMPL_PARENTS)
        off = j - j[np.maximum(parents, 0)]
        off[0] = 0.0
        return off

    def offsets_zup_body(self, betas: np.ndarray | None = None) -> np.ndarray:
        """Offsets (24, 3) in the simulator's Z-up axes and body order: what the humanoid builder
        and :func:`forward_kinematics` take for this body shape."""
        return smpl.yup_to_zup(self.offsets_yup_smpl(betas))[list(smpl.BODY_TO_SMPL)]

    def pelvis_rest_zup(self, betas: np.ndarray | None = None) -> np.ndarray:
        """Rest position (3,) of the pelvis joint in Z-up axes (where the template mesh puts it)."""
        return smpl.yup_to_zup(self.joints(betas)[0])

    def skin(self, betas: np.ndarray | None, local_quats_body: np.ndarray, root_trans: np.ndarray) -> np.ndarray:
        """World vertices ``(..., V, 3)``, Z-up, for poses ``(..., 24, 4)`` (body order) and pelvis
        positions ``(..., 3)``, by linear blend skinning (no pose blend shapes).

        Each joint k moves a rest vertex x by ``G_k (x - J_k) + p_k`` (global rotation G_k and
        position p_k from forward kinematics, rest joint J_k); a vertex blends these with its
        weights. With identity rotations and ``root_trans = pelvis_rest_zup(betas)`` this returns
        the rest mesh exactly.
        """
        q = np.asarray(local_quats_body, dtype=np.float64)
        root = np.asarray(root_trans, dtype=np.float64)
        batch = np.broadcast_shapes(q.shape[:-2], root.shape[:-1])
        q = np.broadcast_to(q, (*batch, smpl.NUM_JOINTS, 4)).reshape(-1, smpl.NUM_JOINTS, 4)
        root = np.broadcast_to(root, (*batch, 3)).reshape(-1, 3)
        rest_v = torch.from_numpy(smpl.yup_to_zup(self.shaped_vertices(betas)).copy())
        rest_j = torch.from_numpy(smpl.yup_to_zup(self.joints(betas))[list(smpl.BODY_TO_SMPL)].copy())
        offsets = smpl.yup_to_zup(self.offsets_yup_smpl(betas))[list(smpl.BODY_TO_SMPL)]
        w = torch.from_numpy(self.weights[:, list(smpl.BODY_TO_SMPL)])
        out = np.empty((q.shape[0], self.num_vertices, 3))
        for s in range(0, q.shape[0], SKIN_CHUNK_FRAMES):
            chunk = slice(s, s + SKIN_CHUNK_FRAMES)
            pos, rot = forward_kinematics(torch.tensor(q[chunk]), torch.tensor(root[chunk]), offsets)
            g = quat_to_matrix(rot)  # (n, 24, 3, 3)
            t = pos - (g @ rest_j.unsqueeze(-1)).squeeze(-1)  # x -> G x + (p - G J)
            blend_g = torch.einsum("vk,nkij->nvij", w, g)
            blend_t = torch.einsum("vk,nki->nvi", w, t)
            out[chunk] = ((blend_g @ rest_v.unsqueeze(-1)).squeeze(-1) + blend_t).numpy()
        return out.reshape(*batch, self.num_vertices, 3)

    def _betas(self, betas: np.ndarray | None) -> np.ndarray:
        b = np.zeros(self.num_betas)
        if betas is None:
            return b
        betas = np.asarray(betas, dtype=np.float64).reshape(-1)
        if betas.size > self.num_betas:
            raise InputFileError(
                self.path, f"{betas.size} betas given but the model has only {self.num_betas} shape directions")
        if not np.isfinite(betas).all():
            raise ValueError("betas contain NaN or inf")
        b[: betas.size] = betas
        return b


def load_smpl_model(path: str | Path) -> SMPLModel:
    """Read and validate an SMPL model (.pkl via the restricted unpickler, or .npz without pickle).

    Every problem (missing key, wrong shape, NaN, a non-standard joint tree) is an
    :class:`InputFileError` naming the file and the key.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "SMPL model file not found")
    suffix = path.suffix.lower()
    if suffix == ".pkl":
        raw = safe_load(path)
        if not isinstance(raw, dict):
            raise InputFileError(path, f"expected a dict of SMPL arrays, found {type(raw).__name__}")
    elif suffix == ".npz":
        raw = _read_npz(path)
    else:
        raise InputFileError(path, f"unsupported SMPL model format {suffix!r} (expected .pkl or .npz)")
    return _validate(path, {str(k): v for k, v in raw.items()})


SMPL_MODEL_MAX_BYTES = 1 << 30
"""An SMPL model .npz declaring more uncompressed bytes is refused unread (the real ones hold ~40 MB)."""


def _read_npz(path: Path) -> dict[str, Any]:
    check_npz_size(path, what="SMPL model", max_entries=256, max_bytes=SMPL_MODEL_MAX_BYTES)
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as e:  # object arrays need pickle: refused
        raise InputFileError(path, f"npz holds object arrays (would need pickle), refused: {e}") from e
    except (OSError, zipfile.BadZipFile, EOFError) as e:
        raise InputFileError(path, f"not a readable npz: {e}") from e


def _validate(path: Path, raw: dict[str, Any]) -> SMPLModel:
    missing = [k for k in _REQUIRED if k not in raw]
    if missing:
        raise InputFileError(path, f"missing SMPL key(s) {missing}; found {sorted(raw)}")
    j = smpl.NUM_JOINTS
    v_template = _dense(path, raw, "v_template", ndim=2)
    n_v = v_template.shape[0]
    _check_shape(path, "v_template", v_template, (None, 3))
    shapedirs = _dense(path, raw, "shapedirs", ndim=3)
    _check_shape(path, "shapedirs", shapedirs, (n_v, 3, None))
    weights = _dense(path, raw, "weights", ndim=2)
    _check_shape(path, "weights", weights, (n_v, j))
    sums = weights.sum(1)
    if (weights < -WEIGHT_SUM_TOL).any() or np.abs(sums - 1.0).max(initial=0.0) > WEIGHT_SUM_TOL:
        worst = sums[np.abs(sums - 1.0).argmax()] if sums.size else float("nan")
        raise InputFileError(path, f"weights: rows must be non-negative and sum to 1 (worst row sums to {worst:.4f})")
    jreg_raw = raw["J_regressor"]
    if sp.issparse(jreg_raw):
        jreg: np.ndarray | sp.csr_matrix = sp.csr_matrix(jreg_raw, dtype=np.float64)
        if not np.isfinite(jreg.data).all():
            raise InputFileError(path, "J_regressor: contains NaN or inf")
    else:
        jreg = _dense(path, raw, "J_regressor", ndim=2)
    _check_shape(path, "J_regressor", jreg, (j, n_v))
    kintree = _dense(path, raw, "kintree_table", ndim=2)
    _check_shape(path, "kintree_table", kintree, (2, j))
    parents = np.where(kintree[0] > j, -1, kintree[0]).astype(np.int64)  # root parent: -1 or 2**32-1
    if tuple(parents) != smpl.SMPL_PARENTS or tuple(kintree[1].astype(np.int64)) != tuple(range(j)):
        raise InputFileError(path, f"kintree_table: not SMPL's 24-joint tree (parents {parents.tolist()})")
    faces = _dense(path, raw, "f", ndim=2)
    _check_shape(path, "f", faces, (None, 3))
    if (faces != np.round(faces)).any() or faces.min(initial=0) < 0 or faces.max(initial=0) >= n_v:
        raise InputFileError(path, f"f: face indices must be integers in [0, {n_v})")
    posedirs = None
    if "posedirs" in raw:
        posedirs = _dense(path, raw, "posedirs", ndim=3)
        _check_shape(path, "posedirs", posedirs, (n_v, 3, None))
    return SMPLModel(path=path, v_template=v_template, shapedirs=shapedirs, J_regressor=jreg,
                     weights=weights, kintree_table=kintree.astype(np.int64), faces=faces.astype(np.int64),
                     posedirs=posedirs)


def _dense(path: Path, raw: dict[str, Any], key: str, ndim: int) -> np.ndarray:
    value = raw[key]
    if sp.issparse(value):
        value = value.toarray()
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InputFileError(path, f"{key}: not a numeric array ({type(value).__name__})") from e
    if arr.ndim != ndim:
        raise InputFileError(path, f"{key}: expected {ndim} dimensions, found shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputFileError(path, f"{key}: contains NaN or inf")
    return arr


def _check_shape(path: Path, key: str, arr: Any, expected: tuple[int | None, ...]) -> None:
    shape = tuple(arr.shape)
    if len(shape) != len(expected) or any(e is not None and e != s for e, s in zip(expected, shape)):
        want = "(" + ", ".join("*" if e is None else str(e) for e in expected) + ")"
        raise InputFileError(path, f"{key}: expected shape {want}, found {shape}")
