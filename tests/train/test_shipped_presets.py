"""Every shipped training preset and sweep grid loads into its typed config (a preset that no longer
validates would otherwise surface only when someone starts that run), and every grid names
training presets that exist for its sports."""

from __future__ import annotations

from pathlib import Path

import pytest

from lma_core.config.loader import load_preset, resolve_preset_path
from lma_core.train.config import PriorConfig, TrackerConfig
from lma_core.train.interact import InteractConfig
from lma_core.train.kinematic_prior import LatentPriorConfig
from lma_core.train.sweep import SweepConfig
from lma_core.train.task import TaskConfig

PRESETS = Path(__file__).resolve().parents[2] / "presets"
KINDS = (("prior_latent_", LatentPriorConfig), ("interact_", InteractConfig), ("task_", TaskConfig),
         ("tracker", TrackerConfig), ("prior", PriorConfig))
"""File-name prefix -> config class, most specific first."""


def _kind(path: Path):
    for prefix, cls in KINDS:
        if path.stem.startswith(prefix):
            return cls
    raise AssertionError(f"{path.name}: no config class for this preset name")


@pytest.mark.parametrize("path", sorted((PRESETS / "train").glob("*.toml")), ids=lambda p: p.stem)
def test_training_preset_loads(path):
    cfg = load_preset(path, _kind(path), [])
    assert cfg.run.total_env_steps > 0


@pytest.mark.parametrize("path", sorted((PRESETS / "sweeps").glob("*.toml")), ids=lambda p: p.stem)
def test_sweep_grid_loads_and_names_existing_presets(path):
    cfg = load_preset(path, SweepConfig, [])
    assert cfg.methods and cfg.seeds and cfg.sports
    for sport in cfg.sports:
        name = cfg.presets.get(sport, f"interact_{sport}_cpu")
        interact = load_preset(resolve_preset_path(f"train/{name}"), InteractConfig, list(cfg.overrides))
        assert interact.env.sport == sport
