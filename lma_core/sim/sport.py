"""A sport preset: everything the physical world of one sport needs, loaded from TOML.

Other layers add their own sub-configs (episode, launch, rewards) as further fields here and
sections in ``presets/<sport>.toml``; ``load_sport`` needs no change for that.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from lma_core.config.loader import load_preset
from lma_core.sim.config import HumanoidConfig, PhysicsConfig, SceneConfig
from lma_core.sim.env_config import EpisodeConfig, LaunchConfig, RewardConfig


@dataclass(frozen=True, kw_only=True)
class SportPreset:
    """One sport's world: scene (table/court, ball, racket), humanoid and physics settings."""

    sport: Literal["table_tennis", "tennis"] = "table_tennis"
    """Which sport this preset describes."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    """Table or court, net, ball, racket, start positions, ball-contact parameters."""
    humanoid: HumanoidConfig = field(default_factory=HumanoidConfig)
    """PD gains, action scales and contact settings of the humanoids."""
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    """Timestep, substeps, integrator and solver."""
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    """Rules of a point, time limits and the targets p_self*, p_ball* (env_config.py)."""
    launch: LaunchConfig = field(default_factory=LaunchConfig)
    """The ball machine (env_config.py)."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """Task reward r_g (Eq. 5 / Eq. 6), match and style weights (env_config.py)."""


def load_sport(name_or_path: str | Path, overrides: list[str] | None = None) -> SportPreset:
    """Load ``presets/<name>.toml`` (or a path), apply ``a.b=value`` overrides, validate."""
    return load_preset(name_or_path, SportPreset, overrides)
