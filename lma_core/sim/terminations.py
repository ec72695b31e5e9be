"""When a point or an episode ends (paper A.1, SMPLOlympics' failure cases), batched over worlds.

Contact-driven faults (missed, out, body touch, ...) are decided by :class:`lma_core.sim.events.Rally`
while it replays the step's contacts. This module adds the checks on the state at the end of the
step and turns faults into episode outcomes:

- ball too high (after a player's shot), ball out of play (far from the table/court or fallen
  below the surface), ball dead for ``max_shot_s`` without a hit;
- a player falls: a non-foot body touched the ground, or a non-foot body origin is lower than
  ``fall_height``;
- in task mode the machine relaunches once a returned ball has had its landing (after
  ``relaunch_delay_s``, a second bounce or leaving play);
- an episode terminates when a player is at fault and is truncated at ``max_episode_s``.
"""

from __future__ import annotations

import torch
from torch import Tensor

from lma_core.sim.ball import Court
from lma_core.sim.env_config import EpisodeConfig
from lma_core.sim.events import MACHINE, REASON, Rally


def check_ball(rally: Rally, ball_pos: Tensor, court: Court, ep: EpisodeConfig) -> None:
    """Faults read from the ball's position at the end of the step and from the shot clock."""
    live = rally.live()
    too_high = live & (rally.striker >= 0) & (ball_pos[:, 2] > ep.ball_max_height)
    rally.end_point(too_high, rally.striker, "too_high")
    away = (ball_pos[:, 0].abs() > ep.out_of_play_x) | (ball_pos[:, 1].abs() > ep.out_of_play_y) \
        | (ball_pos[:, 2] < court.surface_z - ep.below_surface_margin)
    rally.missed_or_out(rally.live() & away, "out_of_play")
    stalled = rally.live() & (rally.shot_time > ep.max_shot_s)
    rally.missed_or_out(stalled, "stalled")


def player_fell(body_pos: Tensor, nonfoot_floor_contact: Tensor, exempt: Tensor, fall_height: float) -> Tensor:
    """(N,P) a player has fallen: non-foot ground contact, or a non-foot body below ``fall_height``.

    ``exempt (24,)`` bool marks the foot bodies, which may touch the ground and be low.
    """
    low = (body_pos[..., 2] < fall_height) & ~exempt
    return nonfoot_floor_contact | low.any(dim=-1)


def check_falls(rally: Rally, fell: Tensor) -> None:
    """A fall is the faller's fault (both players' if both fall); it ends even a pending relaunch."""
    m = fell & (~rally.over).unsqueeze(-1)
    any_m = m.any(-1)
    rally.relaunch = rally.relaunch & ~any_m
    rally.over = rally.over | any_m
    rally.fault = rally.fault | m
    rally.reason = torch.where(any_m, REASON["fall"], rally.reason)


def due_relaunch(rally: Rally, ep: EpisodeConfig) -> None:
    """Task mode: a ball returned into the machine's half is finished after ``relaunch_delay_s``."""
    done = rally.live() & rally.bounced & (rally.receiver() == MACHINE) & (rally.land_time >= ep.relaunch_delay_s)
    rally.relaunch = rally.relaunch | done


def advance_clocks(rally: Rally, dt: float) -> None:
    """Move the episode, shot and landing clocks by one control step."""
    rally.episode_time = rally.episode_time + dt
    rally.episode_steps = rally.episode_steps + 1
    rally.shot_time = rally.shot_time + dt
    rally.land_time = rally.land_time + dt


def outcome(rally: Rally, ep: EpisodeConfig) -> tuple[Tensor, Tensor, Tensor]:
    """``(terminated (N,), truncated (N,), winner (N,))`` at the end of a step.

    terminated: a player was at fault. truncated: the time limit was reached first. winner: the
    player not at fault when exactly one player is (two-player worlds), else -1.
    """
    terminated = rally.over & rally.fault.any(-1)
    # counted in whole control steps: a float clock drifts and would miss the limit by a step
    max_steps = max(1, round(ep.max_episode_s / rally.court.control_dt))
    truncated = ~terminated & (rally.episode_steps >= max_steps)
    if rally.p == 2:
        only = rally.fault.sum(-1) == 1
        winner = torch.where(terminated & only, torch.where(rally.fault[:, 0], 1, 0), -1)
    else:
        winner = torch.full_like(rally.striker, -1)
    return terminated, truncated, winner
