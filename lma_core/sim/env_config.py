"""Episode, ball-machine and reward settings of the sport environments (paper A.1/A.2).

These are sections of a :class:`lma_core.sim.sport.SportPreset` (``[episode]``, ``[launch]``,
``[reward]`` in ``presets/<sport>.toml``). Defaults are the table-tennis values; the tennis
preset overrides what differs.

Geometric ranges are written for **player 0** (who plays from x < 0 and faces +x): "far side"
means x > 0. For player 1 every range is turned 180 degrees about the world z axis
((x, y) -> (-x, -y)), which keeps a right-handed player's forehand on the same side.
Distances are in metres from the net (x = 0) and the centre line (y = 0); heights are world z.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

Range = tuple[float, float]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True, kw_only=True)
class LaunchConfig:
    """The ball machine: where balls start and how they fly into the receiving player's half."""

    first: Literal["toss", "aimed"] = "toss"
    """First ball of an episode: "toss" (SMPLOlympics table tennis: from above the net, horizontal
    speed ``first_speed`` toward the player, no aiming) or "aimed" (like every later ball)."""
    first_toss_share: float = 1.0
    """With ``first = "toss"``: the share of episodes whose first ball is tossed; the others open
    with an aimed ball. A task episode ends at the first miss, so with every first ball tossed a
    policy that returns the toss and nothing else scores a return rate of 0.5 (measured on the
    latent table-tennis policy: 2.0 balls per episode, the toss returned, every aimed ball missed)."""
    first_away_share: float = 0.0
    """Task mode, with ``first = "toss"``: the share of episodes that open with the toss flying
    *away* from the player, into the machine's half (the toss mirrored); the machine plays the
    first real ball ``EpisodeConfig.relaunch_delay_s`` after it bounced there. This is a receiver's
    wait while the opponent serves, which the task stage otherwise never shows: measured in a
    rally of the 60M-step table-tennis policy, the waiting receiver walked 1.2 m off its place
    during the serve and missed the return. Touching that ball is a fault (``wrong_player``); it
    is not one of the counted balls. Drawn from the same uniform as ``first_toss_share`` (toss if
    u < first_toss_share, away if u < first_toss_share + first_away_share), so 0 keeps the random
    stream unchanged. Two-player modes ignore it (their points open with the serve)."""
    first_origin_lo: Vec3 = (0.0, 0.0, 1.4)
    """Lower corner of the box the tossed first ball starts in."""
    first_origin_hi: Vec3 = (0.0, 0.0, 1.4)
    """Upper corner of the box the tossed first ball starts in."""
    first_speed: Range = (2.0, 3.0)
    """Speed (m/s) of the tossed first ball along x, toward the receiving player."""
    first_vy: Range = (-0.4, 0.4)
    """Lateral velocity (m/s) of the tossed first ball."""
    first_vz: Range = (0.0, 0.0)
    """Vertical velocity (m/s) of the tossed first ball."""
    origin_lo: Vec3 = (1.37, -0.7625, 1.3)
    """Lower corner of the launch box of aimed balls (far side: x > 0 for a ball to player 0)."""
    origin_hi: Vec3 = (1.37, 0.7625, 1.6)
    """Upper corner of the launch box of aimed balls."""
    speed: Range = (3.5, 5.0)
    """Horizontal speed (m/s) of aimed balls along x, toward the receiver (paper: 3.5-5; tennis 12-18)."""
    net_clearance: float = 0.03
    """How far (m) above the net top the ball's lowest surface passes, for the flattest aimed ball."""
    land_y: Range = (-0.6, 0.6)
    """Lateral range (m) of the aimed landing point in the receiver's half."""
    land_x_min: float = 0.0
    """Landing points are at least this far (m) from the net (tennis: deep balls only)."""
    land_end_margin: float = 0.05
    """Landing points are at least this far (m) inside the receiver's end line."""
    return_share: float = 0.0
    """Share of the aimed balls that fly like an opponent's return instead of the machine's shot:
    struck lower and farther back (``return_origin_*``), slower (``return_speed``), looping onto
    ``return_land_x/y``. Measured in rallies of the ball-machine-trained table-tennis policy, its
    returns leave the racket at x 1.4-1.7 m, z 0.9-1.25 m, 3.6-4.1 m/s and land 0.6-1.1 m from the
    net: a ball the machine never throws, so the receiver stood where it bounced (``body``
    faults). 0 keeps the machine of paper A.1 alone (and its random stream unchanged)."""
    return_origin_lo: Vec3 = (1.35, -0.5, 0.85)
    """Lower corner of the box where return-like balls leave the (imagined) opponent's racket."""
    return_origin_hi: Vec3 = (1.9, 0.5, 1.3)
    """Upper corner of that box."""
    return_speed: Range = (3.2, 4.6)
    """Horizontal speed (m/s) of return-like balls along x, toward the receiver."""
    return_land_x: Range = (0.4, 1.2)
    """Distance (m) from the net of a return-like ball's landing point in the receiver's half
    (a returning policy aims at p_ball*, 0.3-1.2 m from the net in ``EpisodeConfig.target_x``)."""
    return_land_y: Range = (-0.7, 0.7)
    """Lateral range (m) of a return-like ball's landing point."""

    def __post_init__(self) -> None:
        for name in ("first_speed", "first_vy", "first_vz", "speed", "land_y", "return_speed",
                     "return_land_x", "return_land_y"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name}: lower bound {lo} above upper bound {hi}")
        if self.speed[0] <= 0 or self.first_speed[0] < 0:
            raise ValueError("speed: launch speeds toward the receiver must be positive")
        if not 0.0 <= self.first_toss_share <= 1.0:
            raise ValueError(f"first_toss_share: {self.first_toss_share} is not a share in [0, 1]")
        if not 0.0 <= self.first_away_share <= 1.0 - self.first_toss_share + 1e-9:
            raise ValueError(f"first_away_share: {self.first_away_share} is not a share in [0, 1 - first_toss_share]")
        if not 0.0 <= self.return_share <= 1.0:
            raise ValueError(f"return_share: {self.return_share} is not a share in [0, 1]")
        if self.return_speed[0] <= 0:
            raise ValueError("return_speed: launch speeds toward the receiver must be positive")
        if any(lo > hi for lo, hi in zip(self.return_origin_lo, self.return_origin_hi)):
            raise ValueError("return_origin_lo: a coordinate above return_origin_hi's")


@dataclass(frozen=True, kw_only=True)
class EpisodeConfig:
    """Rules of a point (faults, time limits) and the targets p_self*, p_ball* (paper A.1)."""

    max_episode_s: float = 20.0
    """Time limit (s) of an episode; reaching it truncates (not terminates) the episode."""
    max_shot_s: float = 3.0
    """A ball with no racket hit for this long (s) is dead (rolling, stuck on the net):
    the receiver missed it if it had bounced in, else the striker's shot failed."""
    relaunch_delay_s: float = 0.5
    """Task mode: seconds after a successful landing before the machine launches the next ball
    (earlier if the ball bounces again or leaves play)."""
    ball_max_height: float = 1.8
    """Ball above this height (m, world z) is a fault of the striker (SMPLOlympics: 1.8 table
    tennis, 6 tennis)."""
    out_of_play_x: float = 4.0
    """Ball farther than this (m) from the net along x is out of play."""
    out_of_play_y: float = 3.0
    """Ball farther than this (m) from the centre line along y is out of play."""
    below_surface_margin: float = 0.1
    """Ball centre this far (m) below the playing surface is out of play (fell off the table)."""
    in_bounds_margin: float = 0.0
    """A landing counts as inside when the contact point is within the half plus this margin (m)."""
    volley_is_fault: bool = False
    """Hitting the ball before it bounced in one's own half is a fault (table-tennis rule; off by
    default because SMPLOlympics and the paper do not check it)."""
    fall_height: float = 0.15
    """A player falls when any non-foot body origin is below this height (m, PHC's value)."""
    fall_exempt_bodies: tuple[str, ...] = ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")
    """Bodies allowed below ``fall_height`` and on the floor (the feet)."""
    fall_grace_steps: int = 2
    """Fall checks start this many control steps after a reset (the humanoid settles on its feet)."""
    first_receiver: Literal["random", "player_0", "player_1"] = "random"
    """Two-player modes: who receives the machine's first ball of an episode."""
    target_x: Range = (0.3, 1.2)
    """p_ball*: distance range (m) from the net of the random landing target in the opponent's half."""
    target_y: Range = (-0.6, 0.6)
    """p_ball*: lateral range (m) of the random landing target."""
    self_target_x: float = 2.0
    """p_self*: distance (m) from the net of the agent's target position (SMPLOlympics: the
    stance line 2 m from the net in table tennis, the baseline in tennis)."""
    self_target_z: float = 0.75
    """p_self*: target pelvis height (m, SMPLOlympics' 0.75)."""
    forehand_offset: float = 0.6
    """p_self*: lateral shift (m) of the pelvis target from the predicted ball crossing when the
    ball comes on the racket side, so that the racket, not the body, meets the ball."""
    backhand_offset: float = 0.0
    """p_self*: lateral shift (m) toward the racket side when the ball comes on the other side."""
    max_events_per_step: int = 4
    """Ball contacts handled per control step, in time order; more in one step are dropped."""

    def __post_init__(self) -> None:
        if self.max_episode_s <= 0 or self.max_shot_s <= 0:
            raise ValueError("max_episode_s and max_shot_s must be positive")
        if self.max_events_per_step < 1:
            raise ValueError("max_events_per_step must be at least 1")
        for name in ("target_x", "target_y"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name}: lower bound {lo} above upper bound {hi}")


@dataclass(frozen=True, kw_only=True)
class ReturnShaping:
    """The "return" r_g (``rewards.return_reward``): Eq. 5's structure with SMPLOlympics'
    conditions on the post-hit regime and a landing term that still slopes at 2 m."""

    approach_k_br: float = 4.0
    """Before the hit: weight k of ``exp(-k d_br^2)`` (ball-racket distance; Eq. 5: 4, Eq. 6: 1)."""
    approach_k_st: float = 4.0
    """Before the hit: weight of ``d_st^2`` (distance to p_self*; Eq. 5: 4, Eq. 6: 2)."""
    approach_k_nz: float = 1.0
    """Before the hit: weight of the face tilt ``n_z`` (Eq. 5: 1, Eq. 6: 0)."""
    stay_k: float = 4.0
    """After the hit: ``exp(-stay_k d_st^2)`` scales the post-hit terms (Eq. 5: 4, Eq. 6: 2)."""
    post_constant: float = 2.0
    """After a valid hit: constant per step while the shot is valid (Eq. 5's 2)."""
    landing_scale: float = 1.0
    """After a valid hit: ``exp(-d_lt / landing_scale)``: slope 0.37/m at 1 m, 0.14/m at 2 m
    (Eq. 5's ``exp(-4 d_lt^2)`` is 1e-7 at 2 m: no aiming signal at the first misses)."""
    landing_weight: float = 1.0
    """After a valid hit: weight w of the landing term ``w exp(-d_lt / landing_scale)``. Measured on
    the first latent table-tennis policy (1.00 hits, 0.4 % returns): with w = 1 beside the constant 2,
    a shot that lands 2.2 m off (its balls left the racket at vy -3.4 m/s, off the side of the
    table) earned 2.1 per step against 3.0 for a perfect one, too little to aim by; w = 6 widens
    that gap from 0.9 to 5.3 per step."""
    solid_cos: float = 0.5
    """A hit counts only if |cos| between the face normal and the ball's velocity relative to the
    racket just after it exceeds this (SMPLOlympics: 0.5): a solid face contact, not the rim."""
    max_contacts: int = 2
    """Post-hit terms stop after more racket contacts than this (SMPLOlympics: 2)."""
    invalid_penalty: float = 0.0
    """Per-step reward while the shot is invalid (away from the opponent, rim, too many contacts);
    SMPLOlympics pays -1 beyond its limits, 0 here keeps J comparable with Eq. 5."""
    bonus_radius: float = 0.1
    """Landing bonus once the ball landed within this distance (m) of p_ball* (SMPLOlympics'
    squared error < 0.01, not Eq. 5's 1 cm)."""
    bonus: float = 1.0
    """Weight of the landing bonus (times the stay term, per step after the landing)."""
    count_returns: bool = True
    """Add N_o (balls returned so far) to the post-hit constant, as Eq. 5 and SMPLOlympics do."""
    intercept_weight: float = 0.0
    """Before the hit: weight w of ``w exp(-intercept_k d_bp^2)``, added to the approach term; d_bp
    is the racket's distance from where the ball's predicted path (bounce included) crosses the
    racket's own x plane. Why: ``exp(-k d_br^2)`` pays for being near the ball *now*, which a fast
    ball makes a one- or two-step window; measured on the latent table-tennis policy, aimed balls
    passed its racket 0.25-0.3 m off (median) and it returned 2 % of them after 6M steps with
    flat curves. d_bp is defined during the whole flight. 0 = off (Eq. 5/6's structure)."""
    intercept_k: float = 10.0
    """k of the intercept term: exp(-k d_bp^2) is 0.41 at 0.3 m and 0.9 at 0.1 m."""
    intercept_restitution: float = 0.87
    """Vertical restitution of the surface bounce in the intercept term's flight prediction
    (the latent ball world's table bounce measured 0.84-0.92 at 2.4-3.5 m/s)."""
    intercept_tangential: float = 0.6
    """Horizontal speed kept through that bounce (the ball worlds' hollow-sphere rolling limit,
    3/5, measured 0.60-0.61 on the latent tier's table)."""


@dataclass(frozen=True, kw_only=True)
class RewardConfig:
    """Which task reward r_g (paper Eq. 5 or Eq. 6) and how it mixes with match and style terms."""

    formula: Literal["table_tennis", "tennis", "return"] = "table_tennis"
    """r_g: "table_tennis" = paper Eq. 5 as printed, "tennis" = paper Eq. 6 as printed, "return" =
    the shaped reward that pays for returns (``rewards.return_reward``, settings in ``shaping``)."""
    shaping: ReturnShaping = field(default_factory=lambda: ReturnShaping())
    """Terms of the "return" formula (ignored by the paper's formulas)."""
    match_win: float = 100.0
    """r_match for the winner of a point in match mode (paper: +100)."""
    match_loss: float = -100.0
    """r_match for the loser of a point in match mode (paper: -100)."""
    task_weight: float = 1.0
    """Weight of r_g when a style reward (r_AMP) is plugged in (paper, tennis task stage: 0.5)."""
    style_weight: float = 0.0
    """Weight of the style reward when one is plugged in (paper, tennis task stage: 0.5)."""
