"""Up axes and units of source files, and the world rotation that makes a source Z-up.

Our world is Z-up (x forward, y left). A Y-up source converts with the same swizzle as SMPL,
(x, y, z) -> (z, x, y), so a Y-up character facing +Z ends up facing +x like the humanoid.
"""

from __future__ import annotations

import math

import numpy as np

UNITS: dict[str, float] = {
    "m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "in": 0.0254, "ft": 0.3048,
    "cmu": 0.0254 / 0.45,
}
"""Metres per unit of the unit names a user may give. 'cmu' is the CMU ASF unit (1/0.45 inch)."""

_DETECTABLE = ("m", "dm", "cm", "mm", "inch", "ft", "cmu")

UNIT_SNAP_RATIO = 1.45
"""A detected scale within this factor of a known unit snaps to that unit; beyond it stays raw."""


def parse_axis(axis: str) -> tuple[int, float]:
    """'y', '+z', '-x' -> (axis index, sign)."""
    a = str(axis).strip().lower()
    sign = -1.0 if a.startswith("-") else 1.0
    a = a.lstrip("+-")
    if a not in ("x", "y", "z"):
        raise ValueError(f"up axis must be x, y or z with an optional sign, found {axis!r}")
    return "xyz".index(a), sign


def axis_name(index: int, sign: float) -> str:
    """(1, -1.0) -> '-y'."""
    return ("-" if sign < 0 else "+") + "xyz"[index]


def up_to_zup_matrix(axis: str) -> np.ndarray:
    """Proper rotation C with C @ up = +z; for +y it is the SMPL swizzle (x, y, z) -> (z, x, y)."""
    idx, sign = parse_axis(axis)
    # Cyclic permutations keep handedness: the source axis after `up` in x->y->z->x order becomes +x.
    perm = {1: (2, 0, 1), 2: (0, 1, 2), 0: (1, 2, 0)}[idx]
    c = np.zeros((3, 3))
    for out_row, src in enumerate(perm):
        c[out_row, src] = 1.0
    if sign < 0:  # turn upside down about the new x axis: (x, y, z) -> (x, -y, -z)
        c = np.diag([1.0, -1.0, -1.0]) @ c
    return c


def parse_units(units: str | float | int) -> float:
    """Unit name or metres-per-unit number -> metres per unit."""
    if isinstance(units, (int, float)) and not isinstance(units, bool):
        if not (math.isfinite(units) and units > 0):
            raise ValueError(f"metres per unit must be positive, found {units!r}")
        return float(units)
    key = str(units).strip().lower()
    if key in UNITS:
        return UNITS[key]
    try:
        return parse_units(float(key))
    except ValueError:
        raise ValueError(f"unknown units {units!r}; use one of {', '.join(UNITS)} or metres per unit") from None


def snap_units(metres_per_unit: float) -> tuple[str | None, float]:
    """Closest known unit (in log scale) to a measured scale, if within UNIT_SNAP_RATIO."""
    best = min(_DETECTABLE, key=lambda u: abs(math.log(UNITS[u] / metres_per_unit)))
    if abs(math.log(UNITS[best] / metres_per_unit)) <= math.log(UNIT_SNAP_RATIO):
        return best, UNITS[best]
    return None, metres_per_unit
