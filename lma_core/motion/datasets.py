"""The default training set of the tracker: which clips, why, and the call that builds it.

All CMU clips of ``../shared/data/cmu`` qualify (walks, side steps, runs, strikes and swings,
jumps and turns: the footwork and arm motion of racket sports) plus the upright DeepMimic clips
of the pybullet wheel when it is installed. Acrobatics and floor work (cartwheel, backflip,
roll, crawl, get-ups, spin kick) are left out: a tennis player never needs them and they take
PPO samples from the motions that matter. Each clip carries tags in its metadata.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from lma_core.errors import InputFileError, LmaError
from lma_core.motion.importer import ImportOptions, import_file
from lma_core.motion.library import build_library
from lma_core.motion.quality import clip_quality

DEFAULT_DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
"""The shared mocap folder beside the repository."""

CMU_CLIPS: dict[str, tuple[str, ...]] = {
    "cgspeed/01_01": ("jump", "turn"),
    "cgspeed/131_01": ("walk",),
    "cgspeed/131_03": ("hop",),
    "cgspeed/124_07_swing_window": ("swing", "stand"),
    "cc_rig/002_01": ("walk",),
    "cc_rig/002_03": ("run",),
    "cc_rig/002_04": ("jump", "balance"),
    "cc_rig/002_05": ("strike", "stand"),
    "cc_rig/002_07": ("swing", "lunge", "footwork"),
    "cc_rig/002_08": ("swing", "lunge", "footwork"),
    "cc_rig/002_09": ("swing", "lunge", "footwork"),
    "cc_rig/005_11": ("side_step", "turn"),
    "cc_rig/006_08": ("side_step",),
    "cc_rig/006_09": ("side_step",),
    "cc_rig/006_10": ("run", "turn"),
    "cc_rig/006_14": ("footwork", "jump"),
    "cc_rig/006_15": ("footwork", "jump"),
    "cc_rig/007_01": ("walk",),
    "cc_rig/007_12": ("walk",),
    "cc_rig/002_06": ("bend", "lift"),
    "cc_rig/005_01": ("walk",),
    "cc_rig/005_02": ("footwork", "turn", "balance"),
    "cc_rig/005_03": ("footwork", "turn", "balance"),
    "cc_rig/005_04": ("footwork", "turn", "balance"),
    "cc_rig/005_05": ("footwork", "turn", "balance"),
    "cc_rig/005_06": ("footwork", "turn", "balance"),
    "cc_rig/005_07": ("footwork", "turn", "balance"),
    "cc_rig/005_08": ("footwork", "turn", "balance"),
    "cc_rig/005_09": ("footwork", "turn", "balance"),
    "cc_rig/005_10": ("footwork", "turn", "balance"),
    "cc_rig/005_12": ("footwork", "turn", "balance"),
    "cc_rig/005_13": ("footwork", "turn", "balance"),
    "cc_rig/005_14": ("footwork", "turn", "balance"),
    "cc_rig/005_15": ("footwork", "turn", "balance"),
    "cc_rig/005_16": ("footwork", "turn", "balance"),
    "cc_rig/005_17": ("footwork", "turn", "balance"),
    "cc_rig/005_18": ("footwork", "turn", "balance"),
    "cc_rig/005_19": ("footwork", "turn", "balance"),
    "cc_rig/005_20": ("footwork", "turn", "balance"),
    "cc_rig/006_01": ("walk",),
    "cc_rig/006_02": ("run", "dribble"),
    "cc_rig/006_03": ("run", "dribble"),
    "cc_rig/006_04": ("run", "dribble"),
    "cc_rig/006_05": ("run", "dribble"),
    "cc_rig/006_06": ("walk_back", "dribble"),
    "cc_rig/006_07": ("walk_back", "dribble"),
    "cc_rig/006_12": ("run", "turn", "footwork"),
    "cc_rig/007_02": ("walk",),
    "cc_rig/007_03": ("walk",),
    "cc_rig/007_04": ("walk",),
    "cc_rig/007_06": ("walk",),
    "cc_rig/007_09": ("walk",),
}
"""Every CMU clip of ../shared/data (relative to ``data/cmu``, no suffix), with tags from its
README. Some have real glitches (e.g. a 21 m/s joint speed in cc_rig/005_05): the data-quality
pass (:func:`lma_core.motion.quality.clip_quality_flags`) flags them and a trainer's
``exclude_flags`` / ``LibraryConfig.drop_flags`` decide what trains."""

DEEPMIMIC_INCLUDE: dict[str, tuple[str, ...]] = {
    "walk": ("walk",), "run": ("run",), "jump": ("jump",), "punch": ("strike",), "kick": ("kick", "balance"),
    "spin": ("turn",), "dance_a": ("footwork",), "dance_b": ("footwork",),
}
"""DeepMimic clips in the training set, with tags."""

DEEPMIMIC_EXCLUDE: dict[str, str] = {
    "backflip": "acrobatic", "cartwheel": "acrobatic", "spinkick": "acrobatic", "roll": "floor work",
    "crawl": "floor work", "getup_faceup": "floor work", "getup_facedown": "floor work",
}
"""DeepMimic clips left out, and why."""


def deepmimic_dir() -> Path | None:
    """``pybullet_data``'s motion folder, or None when pybullet is not installed."""
    try:
        import pybullet_data
    except ImportError:
        return None
    d = Path(pybullet_data.getDataPath()) / "data" / "motions"
    return d if d.is_dir() else None


def default_sources(data_dir: Path | None = None, deepmimic: bool = True) -> list[tuple[Path, str, tuple[str, ...]]]:
    """(file, clip name, tags) of the default training set that exist here."""
    data_dir = Path(data_dir) if data_dir is not None else DEFAULT_DATA
    cmu = data_dir / "cmu"
    if not cmu.is_dir():
        raise InputFileError(cmu, "the shared CMU mocap folder is missing (pass --data PATH)")
    out = []
    for rel, tags in CMU_CLIPS.items():
        f = cmu / f"{rel}.bvh"
        if not f.is_file():
            raise InputFileError(f, "listed in the default training set but missing")
        out.append((f, rel, tags))
    dm = deepmimic_dir() if deepmimic else None
    if dm is not None:
        for name, tags in DEEPMIMIC_INCLUDE.items():
            f = dm / f"humanoid3d_{name}.txt"
            if f.is_file():
                out.append((f, f"deepmimic/{name}", tags))
    return out


def build_default_library(out: str | Path, data_dir: Path | None = None, deepmimic: bool = True) -> dict:
    """Import, retarget and save the default training set; returns a JSON-able report."""
    t0 = time.perf_counter()
    clips, rows = [], []
    for f, name, tags in default_sources(data_dir, deepmimic):
        try:
            (clip,) = import_file(f, ImportOptions(), name=name)
        except LmaError as e:
            raise LmaError(f"default training set: {e}") from None
        clip = dataclasses.replace(clip, meta={**clip.meta, "tags": list(tags)})
        clips.append(clip)
        q = clip_quality(clip)
        rows.append({"clip": name, "frames": clip.num_frames, "seconds": round(clip.duration, 2), "tags": list(tags),
                     "feet_on_floor": round(q.foot_on_floor_frac, 3), "max_joint_speed": round(q.max_joint_speed, 2)})
    lib = build_library(clips)
    for row, m in zip(rows, lib.meta):  # the quality flags build_library measured (no clip is dropped here)
        row["flags"] = m["flags"]
    lib.save(out)
    return {"library": str(out), "clips": lib.num_clips, "frames": lib.num_frames, "fps": lib.fps,
            "seconds": round(lib.total_seconds(), 1), "hours": round(lib.total_seconds() / 3600, 4),
            "excluded": {f"deepmimic/{k}": v for k, v in DEEPMIMIC_EXCLUDE.items()} if deepmimic_dir() and deepmimic else {},
            "build_seconds": round(time.perf_counter() - t0, 1), "per_clip": rows}
