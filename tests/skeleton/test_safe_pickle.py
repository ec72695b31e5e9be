"""The restricted unpickler refuses code-running pickles before anything runs, and still reads
what SMPL files contain (numpy, scipy.sparse, chumpy, Python-2 strings)."""

from __future__ import annotations

import builtins
import functools
import os
import pickle
import subprocess
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from lma_core.errors import InputFileError, UnsafePickleError
from lma_core.skeleton.safe_pickle import safe_load
from tests.skeleton.synthetic_smpl import Ch, py2_pickle_bytes


class _Evil:
    def __init__(self, fn, *args):
        self.fn, self.args = fn, args

    def __reduce__(self):
        return self.fn, self.args


def _write(tmp_path: Path, obj: object, name: str = "model.pkl", protocol: int = 2) -> Path:
    p = tmp_path / name
    p.write_bytes(pickle.dumps(obj, protocol=protocol))
    return p


@pytest.mark.parametrize("protocol", [0, 2, 4])
@pytest.mark.parametrize("how", ["os.system", "builtins.exec"])
def test_code_running_pickle_is_refused_and_never_runs(tmp_path: Path, how: str, protocol: int) -> None:
    marker = tmp_path / "pwned"
    if how == "os.system":
        payload = _Evil(os.system, f"touch {marker}")
        refused = os.system.__module__ + ".system"  # 'posix.system' on Linux
    else:
        payload = _Evil(builtins.exec, f"open({str(marker)!r}, 'w').close()")
        refused = "exec"
    # Hidden behind a harmless array, as a real attack would be.
    path = _write(tmp_path, {"v_template": np.zeros((3, 3)), "shapedirs": payload}, protocol=protocol)
    with pytest.raises(UnsafePickleError) as err:
        safe_load(path)
    assert str(path) in str(err.value) and refused in str(err.value)
    assert not marker.exists()
    # Sanity check of the test itself: plain pickle really would have run the payload.
    pickle.loads(path.read_bytes())
    assert marker.exists()


@pytest.mark.parametrize("obj,name", [
    (_Evil(subprocess.Popen, ["true"]), "Popen"),
    (functools.partial(print, "x"), "partial"),
    (Path("/etc/passwd"), "Path"),
    (_Evil(getattr, np.ndarray, "tofile"), "getattr"),  # allowed class, refused accessor
    (_Evil(np.load, "x.npy"), "load"),
])
def test_other_globals_are_refused(tmp_path: Path, obj: object, name: str) -> None:
    path = _write(tmp_path, [obj])
    with pytest.raises(UnsafePickleError, match=name):
        safe_load(path)


def test_codecs_encode_only_latin1(tmp_path: Path) -> None:
    import codecs

    path = _write(tmp_path, _Evil(codecs.encode, "abc", "rot13"))
    with pytest.raises(InputFileError, match="rot13"):
        safe_load(path)


def test_truncated_and_garbage_pickles(tmp_path: Path) -> None:
    good = pickle.dumps({"a": np.arange(100.0)}, protocol=2)
    trunc = tmp_path / "trunc.pkl"
    trunc.write_bytes(good[: len(good) // 2])
    with pytest.raises(InputFileError, match="trunc.pkl") as err:
        safe_load(trunc)
    assert not isinstance(err.value, UnsafePickleError)
    garbage = tmp_path / "garbage.pkl"
    garbage.write_bytes(b"\x00\x01not a pickle at all")
    with pytest.raises(InputFileError, match="garbage.pkl"):
        safe_load(garbage)
    with pytest.raises(InputFileError, match="cannot open"):
        safe_load(tmp_path / "missing.pkl")


@pytest.mark.parametrize("protocol", [0, 2, 4, 5])
def test_numpy_sparse_and_containers_round_trip(tmp_path: Path, protocol: int) -> None:
    rng = np.random.default_rng(0)
    dense = rng.normal(size=(5, 7)) * (rng.uniform(size=(5, 7)) > 0.6)
    obj = {
        "f64": rng.normal(size=(4, 3)), "u32": np.arange(6, dtype=np.uint32).reshape(2, 3),
        "fortran": np.asfortranarray(rng.normal(size=(3, 4))), "scalar": np.float32(1.5),
        "csc": sp.csc_matrix(dense), "csr": sp.csr_matrix(dense), "coo": sp.coo_matrix(dense),
        "nested": [(1, 2.0, "s"), {3, 4}, frozenset({5}), None, True, b"raw"],
    }
    out = safe_load(_write(tmp_path, obj, protocol=protocol))
    for k in ("f64", "u32", "fortran"):
        np.testing.assert_array_equal(out[k], obj[k])
        assert out[k].dtype == obj[k].dtype
    assert out["scalar"] == np.float32(1.5) and out["scalar"].dtype == np.float32
    for k in ("csc", "csr", "coo"):
        assert sp.issparse(out[k]) and out[k].format == k
        np.testing.assert_array_equal(out[k].toarray(), dense)
    assert out["nested"] == obj["nested"]


def test_python2_pickle_with_chumpy_and_old_scipy_names(tmp_path: Path) -> None:
    sd = np.random.default_rng(1).normal(size=(6, 3, 2))
    raw = py2_pickle_bytes({"shapedirs": Ch(sd), "J": sp.csc_matrix(np.eye(3)), "bs_style": "lbs"})
    assert b"chumpy.ch\nCh\n" in raw and b"scipy.sparse.csc\n" in raw
    import pickletools

    assert "BINUNICODE" not in {op.name for op, _, _ in pickletools.genops(raw)}  # py2 str opcodes only
    path = tmp_path / "py2.pkl"
    path.write_bytes(raw)
    out = safe_load(path)
    assert isinstance(out["shapedirs"], np.ndarray)
    np.testing.assert_array_equal(out["shapedirs"], sd)
    np.testing.assert_array_equal(out["J"].toarray(), np.eye(3))
    assert out["bs_style"] == "lbs"
    import sys

    assert "chumpy" not in sys.modules


def test_chumpy_object_without_value_is_a_clear_error(tmp_path: Path) -> None:
    ch = Ch(np.zeros(2))
    del ch.x
    path = tmp_path / "noval.pkl"
    path.write_bytes(py2_pickle_bytes({"shapedirs": ch}))
    with pytest.raises(InputFileError, match="chumpy object without an array"):
        safe_load(path)
