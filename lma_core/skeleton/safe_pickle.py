"""Load SMPL-style pickles without letting them run code.

A pickle is a program: its GLOBAL opcodes name any importable callable and REDUCE calls it, so
``pickle.load`` on a downloaded SMPL model would run whatever the file says. ``safe_load`` allows
only what SMPL model files actually contain: numpy arrays, dtypes and scalars, scipy.sparse
matrices (csc/csr/coo), chumpy arrays and plain containers. Sparse matrices and chumpy objects
are never constructed from the pickle's state directly: they become small shims holding the state
dict, which are turned into real ``scipy.sparse`` matrices / numpy arrays afterwards. Chumpy
itself is never imported. Python-2 pickles (the original SMPL releases) load with latin1.
"""

from __future__ import annotations

import codecs
import collections
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from lma_core.errors import InputFileError, UnsafePickleError


class _StateShim:
    """Stands in for a class we refuse to instantiate: records constructor args and state only."""

    kind = ""
    args: tuple[Any, ...] = ()
    state: Any = None

    def __init__(self, *args: Any) -> None:
        self.args = args
        self.state: Any = None

    def __setstate__(self, state: Any) -> None:
        self.state = state


class _ChumpyShim(_StateShim):
    """A ``chumpy.ch.Ch`` (or subclass): its value lives in ``x`` of the pickled ``__dict__``."""

    kind = "chumpy"


class _SparseShim(_StateShim):
    """A scipy.sparse matrix; ``fmt`` is 'csc', 'csr' or 'coo'."""

    kind = "sparse"
    fmt = ""


_SPARSE_SHIMS = {
    fmt: type(f"_{fmt.capitalize()}Shim", (_SparseShim,), {"fmt": fmt}) for fmt in ("csc", "csr", "coo")
}


def _reconstructor(cls: type, base: type, state: Any) -> Any:
    """``copyreg._reconstructor`` restricted to ``base is object`` (protocol 0/1 object pickles)."""
    if base is not object:
        raise pickle.UnpicklingError(f"copyreg._reconstructor with base {base!r}")
    return object.__new__(cls) if state is None else object.__new__(cls, state)


def _codecs_encode(text: str, encoding: str = "utf-8") -> bytes:
    """``_codecs.encode`` as protocol-2 pickles use it for bytes: latin1 text only."""
    if encoding.replace("-", "").lower() not in ("latin1", "iso88591"):
        raise pickle.UnpicklingError(f"_codecs.encode with encoding {encoding!r}")
    return codecs.encode(text, "latin1")


def _numpy_globals() -> dict[tuple[str, str], Any]:
    """numpy's pickle entry points under the module names numpy 1.x, 2.x and Python 2 wrote."""
    from numpy.core import multiarray, numeric

    out: dict[tuple[str, str], Any] = {("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype}
    for core in ("numpy.core", "numpy._core"):
        out[(f"{core}.multiarray", "_reconstruct")] = multiarray._reconstruct
        out[(f"{core}.multiarray", "scalar")] = multiarray.scalar
        out[(f"{core}.numeric", "_frombuffer")] = numeric._frombuffer
    return out


def _allowed_globals() -> dict[tuple[str, str], Any]:
    out = _numpy_globals()
    for builtins in ("builtins", "__builtin__"):
        for name, obj in (("set", set), ("frozenset", frozenset), ("bytearray", bytearray),
                          ("complex", complex), ("object", object)):
            out[(builtins, name)] = obj
    out[("collections", "OrderedDict")] = collections.OrderedDict
    out[("_codecs", "encode")] = _codecs_encode
    for reg in ("copyreg", "copy_reg"):
        out[(reg, "_reconstructor")] = _reconstructor
    for fmt, shim in _SPARSE_SHIMS.items():
        for module in ("scipy.sparse", f"scipy.sparse.{fmt}", f"scipy.sparse._{fmt}", "scipy.sparse._arrays"):
            out[(module, f"{fmt}_matrix")] = shim
            out[(module, f"{fmt}_array")] = shim
    return out


_ALLOWED = _allowed_globals()


class _RestrictedUnpickler(pickle.Unpickler):
    """An unpickler whose ``find_class`` answers only from the allow-list (or the chumpy shim)."""

    def __init__(self, file: Any, path: Path):
        super().__init__(file, encoding="latin1")
        self._path = path

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _ALLOWED:
            return _ALLOWED[(module, name)]
        if module == "chumpy" or module.startswith("chumpy."):
            return _ChumpyShim
        raise UnsafePickleError(
            self._path,
            f"refused to load global {module}.{name}: only numpy arrays, scipy.sparse matrices, "
            "chumpy arrays and plain containers are allowed in a model pickle",
        )


def safe_load(path: str | Path) -> Any:
    """Unpickle ``path`` allowing only arrays, sparse matrices, chumpy arrays and containers.

    Raises :class:`UnsafePickleError` (naming the file and the refused global) for anything
    else, and :class:`InputFileError` for a missing, truncated or otherwise corrupt file.
    """
    path = Path(path)
    try:
        fh = open(path, "rb")
    except OSError as e:
        raise InputFileError(path, f"cannot open pickle: {e.strerror or e}") from e
    with fh:
        try:
            raw = _RestrictedUnpickler(fh, path).load()
        except UnsafePickleError:
            raise
        except (EOFError, pickle.UnpicklingError, ValueError, TypeError, AttributeError,
                IndexError, KeyError, MemoryError, OverflowError, UnicodeDecodeError) as e:
            raise InputFileError(path, f"not a readable pickle (truncated or corrupt): {type(e).__name__}: {e}") from e
    return _resolve(raw, path)


def _resolve(obj: Any, path: Path) -> Any:
    """Replace shims by numpy arrays / scipy.sparse matrices, recursing through containers."""
    if isinstance(obj, _ChumpyShim):
        return _chumpy_array(obj, path)
    if isinstance(obj, _SparseShim):
        return _sparse_matrix(obj, path)
    if isinstance(obj, dict):
        return type(obj)((k, _resolve(v, path)) for k, v in obj.items())
    if isinstance(obj, (list, tuple)):
        return type(obj)(_resolve(v, path) for v in obj)
    if isinstance(obj, np.ndarray) and obj.dtype == object:
        out = np.empty(obj.shape, dtype=object)
        for idx, v in np.ndenumerate(obj):
            out[idx] = _resolve(v, path)
        return out
    if not isinstance(obj, _LEAF_TYPES):
        raise InputFileError(path, f"unexpected object of type {type(obj).__name__} in pickle")
    return obj


_LEAF_TYPES = (np.ndarray, np.generic, np.dtype, str, bytes, bytearray, int, float, complex, bool,
               set, frozenset, type(None))
"""What may remain in a loaded pickle after shims are resolved (a bare ``object()`` may not)."""


def _chumpy_array(shim: _ChumpyShim, path: Path) -> np.ndarray:
    state = shim.state if isinstance(shim.state, dict) else {}
    value = state.get("x", state.get("a"))
    if value is None:
        raise InputFileError(path, f"chumpy object without an array value (state keys: {sorted(map(str, state))})")
    return np.asarray(_resolve(value, path))


def _sparse_matrix(shim: _SparseShim, path: Path) -> sp.spmatrix:
    state = shim.state if isinstance(shim.state, dict) else {}
    shape = state.get("_shape", state.get("shape"))
    try:
        shape = tuple(int(s) for s in shape)
        data = np.asarray(state["data"])
        if shim.fmt == "coo":
            row, col = state["coords"] if "coords" in state else (state["row"], state["col"])
            return sp.coo_matrix((data, (np.asarray(row), np.asarray(col))), shape=shape)
        cls = sp.csc_matrix if shim.fmt == "csc" else sp.csr_matrix
        return cls((data, np.asarray(state["indices"]), np.asarray(state["indptr"])), shape=shape)
    except (KeyError, TypeError, ValueError) as e:
        raise InputFileError(path, f"malformed {shim.fmt} sparse matrix in pickle: {type(e).__name__}: {e}") from e
