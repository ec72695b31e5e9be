"""One entry point for every motion file: pick the reader by suffix, retarget, report.

``import_paths`` takes files and folders (searched recursively), imports what it can and
returns the failures beside the clips, so one corrupt file in a folder of a thousand does not
stop the rest. Every failure is an :class:`~lma_core.errors.LmaError` with the file named.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from lma_core.errors import InputFileError, LmaError
from lma_core.motion.amass import read_amass
from lma_core.motion.bvh import read_bvh
from lma_core.motion.clip import SmplClip
from lma_core.motion.deepmimic import read_deepmimic
from lma_core.motion.joint_maps import JointMap, detect_joint_map
from lma_core.motion.retarget import RetargetConfig, retarget
from lma_core.motion.smpl_pose import read_smpl_pickle
from lma_core.motion.source import MAX_FPS, MIN_FPS, SourceMotion

SUFFIXES = {".bvh": "bvh", ".npz": "amass", ".pkl": "smpl_pkl", ".pickle": "smpl_pkl", ".txt": "deepmimic",
            ".json": "deepmimic"}
"""File suffixes the importer reads and the reader each goes to."""


@dataclass(frozen=True, kw_only=True)
class ImportOptions:
    """What the user may tell the importer about the files."""

    joint_map: JointMap | None = None
    """Joint map for BVH/DeepMimic sources; None = the shipped map that fits."""
    units: str | float | None = None
    """Source units (name or metres per unit); None = the map's, else detected."""
    up_axis: str | None = None
    """Source up axis ('y', '-z', ...); None = the format's, else detected."""
    fps: float | None = None
    """Frame rate to use instead of the file's (and for files that have none)."""
    retarget: RetargetConfig = field(default_factory=RetargetConfig)
    """Retargeting and floor settings."""


def _with_fps(src: SourceMotion, fps: float | None) -> SourceMotion:
    if fps is None:
        return src
    if not (MIN_FPS <= fps <= MAX_FPS):
        raise InputFileError(src.path, f"--fps {fps:g} is outside [{MIN_FPS:g}, {MAX_FPS:g}]")
    return dataclasses.replace(src, fps=float(fps))


def import_file(path: str | Path, opts: ImportOptions | None = None, name: str | None = None) -> list[SmplClip]:
    """All clips in one file (a PHC pickle may hold many), on the SMPL skeleton."""
    opts = opts or ImportOptions()
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no such file")
    kind = SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise InputFileError(path, f"unknown motion format {path.suffix!r}; readable: {', '.join(sorted(SUFFIXES))}")
    floor = opts.retarget.floor
    if kind == "amass":
        clips = [read_amass(path, fps=opts.fps, up_axis=opts.up_axis, floor=floor)]
    elif kind == "smpl_pkl":
        clips = read_smpl_pickle(path, fps=opts.fps, up_axis=opts.up_axis, floor=floor)
    else:
        src = _with_fps(read_bvh(path) if kind == "bvh" else read_deepmimic(path), opts.fps)
        jmap = opts.joint_map or detect_joint_map(src.joint_names, path)
        clips = [retarget(src, jmap, opts.retarget, units=opts.units, up_axis=opts.up_axis)]
    if name is not None:
        clips = [dataclasses.replace(c, name=name if len(clips) == 1 else f"{name}/{c.name}") for c in clips]
    return clips


def find_motion_files(paths: Iterable[str | Path]) -> list[tuple[Path, str]]:
    """(file, clip name) for files given directly and readable files under given folders."""
    out: list[tuple[Path, str]] = []
    for p in map(Path, paths):
        if p.is_dir():
            for f in sorted(q for q in p.rglob("*") if q.is_file() and q.suffix.lower() in SUFFIXES):
                out.append((f, f.relative_to(p).with_suffix("").as_posix()))
        else:
            out.append((p, p.stem))
    return out


def import_paths(paths: Iterable[str | Path], opts: ImportOptions | None = None,
                 progress: Callable[[Path], None] | None = None) -> tuple[list[SmplClip], list[tuple[str, str]]]:
    """Import files and folders; returns (clips with unique names, [(file, error message)])."""
    clips: list[SmplClip] = []
    failures: list[tuple[str, str]] = []
    seen: set[str] = set()
    for f, name in find_motion_files(paths):
        if progress is not None:
            progress(f)
        try:
            got = import_file(f, opts, name=name)
        except LmaError as e:
            failures.append((str(f), str(e)))
            continue
        for c in got:
            unique, k = c.name, 2
            while unique in seen:
                unique, k = f"{c.name}#{k}", k + 1
            seen.add(unique)
            clips.append(c if unique == c.name else dataclasses.replace(c, name=unique))
    return clips, failures
