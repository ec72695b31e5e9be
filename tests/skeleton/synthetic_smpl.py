"""A small, valid SMPL-format model built from scratch, written as .npz and as a Python-2-style
latin1 pickle (py2 ``str`` opcodes, a scipy.sparse J_regressor under scipy's old module name, and
chumpy ``Ch`` objects), so loaders are tested without a licensed SMPL file. Reusable by other
test packages: ``from tests.skeleton.synthetic_smpl import build_arrays, write_npz, write_py2_pickle``."""

from __future__ import annotations

import pickle
import struct
import sys
import types
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from lma_core.skeleton import smpl

VERTS_PER_JOINT = 12


def build_arrays(seed: int = 0, num_betas: int = 10) -> dict[str, np.ndarray]:
    """SMPL keys for a 24 * 12 = 288-vertex body: a vertex cloud around each neutral rest joint.

    Each vertex is weighted fully to its home joint, except every third one, which is split
    60/40 with its home joint's parent (so skinning tests see blended vertices too).
    """
    rng = np.random.default_rng(seed)
    rest = np.zeros((24, 3))
    for j, p in enumerate(smpl.SMPL_PARENTS):
        rest[j] = smpl.NEUTRAL_PELVIS_REST_YUP if p < 0 else rest[p] + smpl.NEUTRAL_OFFSETS_YUP_SMPL[j]
    home = np.repeat(np.arange(24), VERTS_PER_JOINT)
    v_template = rest[home] + rng.normal(scale=0.03, size=(home.size, 3))
    weights = np.zeros((home.size, 24))
    weights[np.arange(home.size), home] = 1.0
    for v in range(0, home.size, 3):
        p = smpl.SMPL_PARENTS[home[v]]
        if p >= 0:
            weights[v, home[v]], weights[v, p] = 0.6, 0.4
    jreg = np.zeros((24, home.size))
    for j in range(24):
        cols = np.flatnonzero(home == j)
        w = rng.uniform(0.5, 1.5, size=cols.size)
        jreg[j, cols] = w / w.sum()
    kintree = np.array([[2**32 - 1, *smpl.SMPL_PARENTS[1:]], list(range(24))], dtype=np.uint32)
    faces = np.stack([np.arange(home.size - 2), np.arange(1, home.size - 1), np.arange(2, home.size)], 1)
    return {
        "v_template": v_template,
        "shapedirs": rng.normal(scale=0.01, size=(home.size, 3, num_betas)),
        "posedirs": rng.normal(scale=0.001, size=(home.size, 3, 207)),
        "J_regressor": jreg,
        "weights": weights,
        "kintree_table": kintree,
        "f": faces.astype(np.uint32),
    }


def write_npz(arrays: dict[str, np.ndarray], path: Path) -> Path:
    np.savez(path, **arrays)
    return path


class Ch:
    """Looks like ``chumpy.ch.Ch`` to pickle: the value in ``x`` plus some chumpy bookkeeping."""

    def __init__(self, x: np.ndarray):
        self.x = x
        self._dirty_vars = set()
        self._itr = None


Ch.__module__ = "chumpy.ch"
Ch.__qualname__ = "Ch"


class _Py2Pickler(pickle._Pickler):  # type: ignore[name-defined]
    """Writes text and bytes with Python 2's ``str`` opcodes, as the original SMPL pickles do."""

    dispatch = pickle._Pickler.dispatch.copy()  # type: ignore[attr-defined]

    def save_py2_str(self, obj: str | bytes) -> None:
        data = obj if isinstance(obj, bytes) else obj.encode("latin1")
        if len(data) < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([len(data)]) + data)
        else:
            self.write(pickle.BINSTRING + struct.pack("<i", len(data)) + data)
        self.memoize(obj)

    dispatch[bytes] = save_py2_str
    dispatch[str] = save_py2_str


def py2_pickle_bytes(obj: object) -> bytes:
    """Protocol-2 bytes of ``obj`` in Python 2's dialect, with ``Ch`` resolvable as chumpy.ch.Ch."""
    import io

    fake = types.ModuleType("chumpy.ch")
    fake.Ch = Ch  # type: ignore[attr-defined]
    saved = {k: sys.modules.get(k) for k in ("chumpy", "chumpy.ch")}
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = types.ModuleType("chumpy"), fake
    try:
        buf = io.BytesIO()
        _Py2Pickler(buf, protocol=2).dump(obj)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    # Old scipy (the SMPL era) named the module scipy.sparse.csc; GLOBAL lines are newline-terminated.
    return buf.getvalue().replace(b"scipy.sparse._csc\n", b"scipy.sparse.csc\n")


def write_py2_pickle(arrays: dict[str, np.ndarray], path: Path) -> Path:
    """The model as SMPL ships it: sparse J_regressor, chumpy shapedirs / v_template."""
    obj: dict[str, object] = dict(arrays)
    obj["J_regressor"] = sp.csc_matrix(arrays["J_regressor"])
    obj["shapedirs"] = Ch(arrays["shapedirs"])
    obj["v_template"] = Ch(arrays["v_template"])
    obj["bs_style"] = "lbs"
    path.write_bytes(py2_pickle_bytes(obj))
    return path
