"""AMASS ``.npz`` files into SMPL clips.

Keys (REFERENCE.md §7): ``poses`` (F x 156 for SMPL-H, F x 72 for SMPL; the body is the first 66
values), ``trans`` (F x 3), ``betas``, ``gender`` (str or bytes), the frame rate under
``mocap_framerate``, ``mocap_frame_rate`` or ``fps``. AMASS worlds are Z-up with the floor at
z = 0. Read with ``allow_pickle=False``: an npz holding object arrays is refused, never unpickled.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lma_core.errors import InputFileError
from lma_core.npz_limits import check_npz_size
from lma_core.motion.clip import SmplClip
from lma_core.motion.floor import FloorConfig
from lma_core.motion.smpl_pose import clip_from_pose_dict

AMASS_UP = "+z"
"""AMASS stores every subject in a Z-up world."""


def read_npz_dict(path: str | Path) -> dict[str, np.ndarray]:
    """All arrays of an npz (no pickle); object arrays are skipped, not loaded."""
    path = Path(path)
    out: dict[str, np.ndarray] = {}
    check_npz_size(path, what=".npz of arrays")  # a zip bomb is refused before np.load inflates it (missing: below)
    try:
        z = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputFileError(path, "file not found") from None
    except Exception as e:  # noqa: BLE001 - a damaged archive raises anything from zipfile's parser
        raise InputFileError(path, f"not a readable .npz (truncated or corrupt): {type(e).__name__}: {e}") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise InputFileError(path, "a single .npy array, not an .npz archive of named arrays")
    with z:
        for k in z.files:
            try:
                out[k] = z[k]
            except ValueError as e:
                if "allow_pickle" in str(e):  # an object array: it would need pickle, so skip it
                    continue
                raise InputFileError(path, f"array '{k}' is unreadable (truncated or corrupt): {e}") from None
            except Exception as e:  # noqa: BLE001 - parsing a damaged member raises anything from zlib to tokenize
                raise InputFileError(path, f"array '{k}' is unreadable (truncated or corrupt): {type(e).__name__}: {e}") from None
    return out


def read_amass(path: str | Path, *, fps: float | None = None, up_axis: str | None = None,
               floor: FloorConfig | None = None) -> SmplClip:
    """One AMASS sequence as an SMPL clip on the neutral skeleton."""
    path = Path(path)
    d = read_npz_dict(path)
    if "poses" not in d:
        what = " (an AMASS shape.npz holds only betas)" if "betas" in d else ""
        raise InputFileError(path, f"no 'poses' array{what}; keys: {sorted(d)}")
    return clip_from_pose_dict(path, path.stem, d, fps=fps, up_axis=up_axis or AMASS_UP,
                               floor=floor or FloorConfig(), fmt="amass")
