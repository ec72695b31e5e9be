"""Evaluation settings (``presets/eval.toml``): the paper's §5 protocol as typed, documented values.

Every number an analysis uses (trial counts, group sizes, significance levels, Elo scale,
bootstrap draws, Sobol base samples, bins, thresholds) is a field here, so a user changes the
protocol in the preset or with ``--set key=value``, never in code.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from lma_core.config.loader import load_preset


@dataclass(frozen=True, kw_only=True)
class StatsConfig:
    """Group comparisons (Welch's ANOVA, Games-Howell post hoc)."""

    group_size: int = 100
    """Trials averaged into one sample (paper: 10,000 trials as 100 means of 100, so the means
    are close to normal by the central limit theorem)."""
    star_levels: tuple[float, ...] = (0.05, 0.01)
    """p-value thresholds for one star each (paper: * p < 0.05, ** p < 0.01)."""

    def __post_init__(self) -> None:
        if self.group_size < 1:
            raise ValueError("group_size must be positive")
        if list(self.star_levels) != sorted(self.star_levels, reverse=True) or not all(0 < a < 1 for a in self.star_levels):
            raise ValueError("star_levels must be decreasing probabilities in (0, 1)")


@dataclass(frozen=True, kw_only=True)
class RallyTrialsConfig:
    """Rally trials played by a pairing of players in batched worlds (Fig. 5)."""

    trials: int = 10000
    """Rally trials per pairing (paper: 10,000)."""
    worlds: int = 32
    """Parallel worlds of the batched ``SportVecEnv``."""
    max_steps: int = 200000
    """Control steps at most per pairing (a pairing that never ends its points stops here)."""
    physics_threads: int = 1
    """MuJoCo threads of the batched env."""
    seed: int = 0
    """Seed of the env's random stream (launches, targets)."""


@dataclass(frozen=True, kw_only=True)
class EloConfig:
    """Round robin among checkpoints, ratings by a Bradley-Terry fit on the Elo scale (Fig. 9)."""

    matches_per_pair: int = 100
    """Matches (points in ``match`` mode) per pair of players (paper: 100)."""
    base: float = 1500.0
    """Mean rating of the pool."""
    scale: float = 400.0
    """Elo scale: a difference of ``scale`` means 10:1 odds."""
    bootstrap: int = 1000
    """Bootstrap resamples of the match outcomes for the confidence intervals."""
    ci: float = 0.95
    """Confidence level of the intervals."""
    prior_games: float = 0.5
    """Ridge penalty as virtual games: keeps a player who won or lost everything finite
    (each rating is pulled toward the mean as if it had drawn this many games)."""
    seed: int = 0
    """Seed of the bootstrap and of the matches."""


@dataclass(frozen=True, kw_only=True)
class SobolConfig:
    """Sobol sensitivity of a network's output to its inputs (Fig. 6, Fig. 20)."""

    base_samples: int = 1000
    """Saltelli base samples N (paper: 1000 -> N (2D + 2) evaluations with D inputs)."""
    components: int = 3
    """Principal components of the outputs analysed (paper: the first three)."""
    second_order: bool = False
    """Saltelli's second-order design: N (2D + 2) evaluations as in the paper (78,000 for the
    LMA's 38 inputs); off, N (D + 2) give the same S1 and ST (all the paper reports) at about
    half the cost, which matters for pi_h's 379 inputs."""
    resamples: int = 100
    """Bootstrap resamples of SALib's confidence intervals."""
    batch: int = 8192
    """Network evaluations per forward pass."""
    seed: int = 0
    """Seed of the Sobol sequence scrambling and the bootstrap."""


@dataclass(frozen=True, kw_only=True)
class LatentConfig:
    """PCA of latents z (Fig. 17) and a latent trajectory before/after adjustment (Fig. 18)."""

    samples: int = 10000
    """Task-stage latents the PCA is fitted on (paper: 10,000)."""
    trajectory_steps: int = 30
    """Length of the plotted trajectory (paper: 30 steps)."""
    density_bins: int = 60
    """Histogram bins per axis of the density overlays."""


@dataclass(frozen=True, kw_only=True)
class LandingConfig:
    """Landing maps on the opponent's half conditioned on the opponent's state (Fig. 7, 8, 10)."""

    bins: int = 3
    """Bins of the opponent-state value (paper: near / medium / far, low / medium / high)."""
    grid: tuple[int, int] = (24, 16)
    """Heat-map cells along (x, y) of the opponent's half."""


@dataclass(frozen=True, kw_only=True)
class CurvesConfig:
    """Learning curves of run folders, mean and std over seeds (Fig. 3, 13-16)."""

    metrics: tuple[str, ...] = ("charts/J", "eval/J", "charts/hit_rate", "charts/return_rate")
    """Metric names (``metrics.csv``) plotted, those present."""
    grid_points: int = 100
    """Points of the common step grid the seeds are interpolated on."""
    smooth: int = 1
    """Moving-average window (logged points) applied to each run before averaging (1: none)."""


@dataclass(frozen=True, kw_only=True)
class TimingConfig:
    """Per-action compute time per method (Fig. 12)."""

    groups: int = 100
    """Means compared per method (paper: 100)."""
    per_group: int = 100
    """Timings averaged into each mean (paper: 100)."""
    warmup: int = 20
    """Untimed actions first (caches, lazy construction)."""


@dataclass(frozen=True, kw_only=True)
class MotionConfig:
    """Motion quality of Rallies and of the motion library (same definitions for both)."""

    contact_height: float = 0.05
    """A foot body whose frame is below this height (m) is in contact: its horizontal speed then is skating."""
    limit_margin: float = 0.0
    """A hinge angle beyond its range (``JOINT_RANGE``) plus this margin (rad) is a violation."""
    fall_height: float = 0.3
    """A library clip's pelvis below this height (m) counts as fallen (rallies count ``fall`` events)."""
    rallies: int = 3
    """Rallies generated per pairing (seeds 0 .. rallies-1)."""
    rally_seconds: float = 20.0
    """Length of each generated rally (s)."""


@dataclass(frozen=True, kw_only=True)
class PhysicsPassConfig:
    """The physics pass over a latent-tier rally (``lma eval physics-pass``, ``lma_core.eval.physics_pass``)."""

    tracker_preset: str = "tracker_cpu"
    """Tracker preset whose evaluation tests are applied (``termination_distance`` for the strict
    test, ``success_mean_distance`` / ``success_exclude`` for the PHC-style one); the actions keep
    the checkpoint's own settings (action mode, velocity lead)."""
    hit_window_frames: int = 2
    """A kinematic hit survives if the re-simulated ball touches the same player's racket within
    this many frames of it (the recorded event and the contact step may be a frame apart; 2 allows one more)."""
    ground_baseline: bool = True
    """Also follow each player's points in the tracker's own training scene (flat ground, no
    racket, no ball), to tell what the sport scene adds to the falls."""
    physics_threads: int = 1
    """MuJoCo threads."""

    def __post_init__(self) -> None:
        if self.hit_window_frames < 0:
            raise ValueError("hit_window_frames must be >= 0")
        if self.physics_threads < 1:
            raise ValueError("physics_threads must be >= 1")


REPORT_SECTIONS = ("curves", "rally_counts", "elo", "timing", "sobol", "latent", "landing", "motion")
"""Every analysis ``lma report`` can run, in report order."""


@dataclass(frozen=True, kw_only=True)
class ReportConfig:
    """What ``lma report`` runs over a folder of runs."""

    sections: tuple[str, ...] = REPORT_SECTIONS
    """Analyses to run (a subset of :data:`REPORT_SECTIONS`, in report order)."""
    checkpoint: Literal["final", "best", "latest"] = "final"
    """Which checkpoint of a run plays in rally counts, timing, Sobol, latent, landing and motion
    (``latest``: the newest ``ckpt/step_*``; Elo always plays every dumped checkpoint)."""
    pairings: tuple[str, ...] = ()
    """Pairings to add beside the runs' players, e.g. ``["scripted"]``; single specs with a
    checkpoint also join the Elo round robin and, if latent players, the latent overlays."""
    landing_field: str = "racket_x"
    """Opponent state the landing maps are binned by."""
    landing_pairing: str = ""
    """Pairing whose shots are mapped (empty: the first player)."""
    library: str = "runs/motion/train_lib.npz"
    """Motion library the motion quality is compared with (section skipped when absent)."""

    def __post_init__(self) -> None:
        bad = [s for s in self.sections if s not in REPORT_SECTIONS]
        if bad:
            raise ValueError(f"unknown report section {bad[0]!r}; sections: {', '.join(REPORT_SECTIONS)}")


@dataclass(frozen=True, kw_only=True)
class EvalConfig:
    """Everything ``lma eval`` and ``lma report`` use (``presets/eval.toml``)."""

    sport: str = "table_tennis"
    """Sport preset of rallies, matches and observations."""
    stats: StatsConfig = field(default_factory=StatsConfig)
    """Grouping of trials and significance stars."""
    rally: RallyTrialsConfig = field(default_factory=RallyTrialsConfig)
    """Rally / match trials in batched worlds (also the worlds that record observations)."""
    elo: EloConfig = field(default_factory=EloConfig)
    """Round robin and rating fit."""
    sobol: SobolConfig = field(default_factory=SobolConfig)
    """Sobol sensitivity."""
    latent: LatentConfig = field(default_factory=LatentConfig)
    """Latent PCA and trajectory (``samples`` also sizes the observations Sobol and landing record)."""
    landing: LandingConfig = field(default_factory=LandingConfig)
    """Landing maps."""
    curves: CurvesConfig = field(default_factory=CurvesConfig)
    """Learning curves."""
    timing: TimingConfig = field(default_factory=TimingConfig)
    """Per-action compute time."""
    motion: MotionConfig = field(default_factory=MotionConfig)
    """Motion quality."""
    physics_pass: PhysicsPassConfig = field(default_factory=PhysicsPassConfig)
    """The physics pass over latent-tier rallies."""
    report: ReportConfig = field(default_factory=ReportConfig)
    """What ``lma report`` runs."""


def load_eval_config(preset: str | Path | None = None, overrides: list[str] | None = None) -> EvalConfig:
    """``presets/eval.toml`` (or another eval preset) with ``a.b=value`` overrides."""
    return load_preset(preset or "eval", EvalConfig, overrides)
