"""The default training set: every listed CMU clip exists, acrobatics stay out, and (slow) the
whole set builds into a library the trainer can load."""

from __future__ import annotations

from pathlib import Path

import pytest

from lma_core.errors import InputFileError
from lma_core.motion.datasets import CMU_CLIPS, DEEPMIMIC_EXCLUDE, DEEPMIMIC_INCLUDE, build_default_library, default_sources
from lma_core.motion.library import MotionLibrary


def test_default_sources_cover_every_cmu_clip(shared_data: Path) -> None:
    srcs = default_sources(shared_data, deepmimic=True)
    names = [n for _, n, _ in srcs]
    on_disk = {f"{p.parent.name}/{p.stem}" for p in (shared_data / "cmu").rglob("*.bvh")}
    assert on_disk == set(CMU_CLIPS) <= set(names)
    assert not any(n.endswith(("cartwheel", "backflip")) for n in names)
    assert not set(DEEPMIMIC_INCLUDE) & set(DEEPMIMIC_EXCLUDE)


def test_missing_data_folder_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match="shared CMU mocap folder is missing"):
        default_sources(tmp_path)


@pytest.mark.slow
def test_build_default_library(shared_data: Path, tmp_path: Path) -> None:
    report = build_default_library(tmp_path / "train.npz", shared_data)
    lib = MotionLibrary.load(tmp_path / "train.npz")
    assert lib.num_clips == report["clips"] >= len(CMU_CLIPS)
    assert all("tags" in m for m in lib.meta)
