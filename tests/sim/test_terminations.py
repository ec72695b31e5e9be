"""Termination rules: ball too high / out of play / stalled, falls, relaunch timing, outcomes."""

from __future__ import annotations

import torch

from lma_core.sim.ball import Court
from lma_core.sim.constants import BODY_NAMES
from lma_core.sim.env_config import EpisodeConfig
from lma_core.sim.events import REASON, Rally
from lma_core.sim.terminations import (
    advance_clocks, check_ball, check_falls, due_relaunch, outcome, player_fell,
)

TT = Court(half_length=1.37, half_width=0.7625, surface_z=0.76, net_top=0.9125, ball_radius=0.02)
EP = EpisodeConfig(ball_max_height=1.8, out_of_play_x=4.0, out_of_play_y=3.0, below_surface_margin=0.1,
                   max_shot_s=3.0, relaunch_delay_s=0.5, max_episode_s=20.0)


def _rally(n: int, p: int = 2) -> Rally:
    r = Rally(n, p, TT, EP, torch.device("cpu"), 1 / 120)
    r.new_episode(torch.ones(n, dtype=torch.bool), torch.zeros(n, dtype=torch.long))
    return r


def test_ball_checks():
    r = _rally(5)
    r.striker[:] = torch.tensor([0, -1, 0, 1, 1])
    r.target_side[:] = torch.tensor([1, 0, 1, 0, 0])
    r.bounced[:] = torch.tensor([False, False, False, True, False])
    r.shot_time[:] = torch.tensor([0.0, 0.0, 0.0, 0.0, 3.5])
    ball = torch.tensor([
        [0.5, 0.0, 1.9],   # player 0's shot flies above 1.8 m: player 0's fault
        [0.5, 0.0, 1.9],   # the machine's ball may fly high: no fault
        [0.5, 3.5, 1.0],   # beyond |y| = 3 without a bounce: the striker's (player 0's) fault
        [-4.5, 0.0, 0.8],  # bounced in player 0's half, now 4.5 m behind the net: player 0 missed
        [0.5, 0.0, 1.0],   # 3.5 s since the last hit (> 3 s): dead, not bounced -> striker 1's fault
    ])
    check_ball(r, ball, TT, EP)
    assert r.over.tolist() == [True, False, True, True, True]
    assert r.fault.tolist() == [[True, False], [False, False], [True, False], [True, False], [False, True]]
    assert r.reason.tolist() == [REASON["too_high"], 0, REASON["out_of_play"], REASON["missed"], REASON["stalled"]]
    r2 = _rally(1)
    check_ball(r2, torch.tensor([[-1.0, 0.0, 0.6]]), TT, EP)  # machine ball below the table plane
    assert r2.relaunch.tolist() == [True] and not r2.over.any()


def test_player_fell():
    exempt = torch.tensor([b in EP.fall_exempt_bodies for b in BODY_NAMES])
    body = torch.full((3, 2, 24, 3), 1.0)
    body[0, 0, BODY_NAMES.index("L_Toe"), 2] = 0.02   # a toe near the floor is normal
    body[1, 1, BODY_NAMES.index("Head"), 2] = 0.10    # the head below 0.15 m: fallen
    contact = torch.zeros(3, 2, dtype=torch.bool)
    contact[2, 0] = True                               # a non-foot geom touched the floor
    fell = player_fell(body, contact, exempt, 0.15)
    assert fell.tolist() == [[False, False], [False, True], [True, False]]


def test_falls_end_the_point_and_cancel_a_relaunch():
    r = _rally(3)
    r.relaunch[1] = True
    check_falls(r, torch.tensor([[True, False], [False, True], [True, True]]))
    assert r.over.tolist() == [True, True, True] and not r.relaunch.any()
    assert r.fault.tolist() == [[True, False], [False, True], [True, True]]
    term, trunc, winner = outcome(r, EP)
    assert term.tolist() == [True, True, True] and winner.tolist() == [1, 0, -1]  # both fell: no winner


def test_relaunch_after_delay_and_clocks():
    r = _rally(2, p=1)
    r.striker[:] = 0
    r.target_side[:] = 1  # ball returned toward the machine's half
    r.bounced[:] = True
    r.land_time[:] = torch.tensor([0.45, 0.0])
    due_relaunch(r, EP)
    assert r.relaunch.tolist() == [False, False]
    advance_clocks(r, 1 / 30)  # 0.45 + 0.0333 = 0.483 < 0.5
    due_relaunch(r, EP)
    assert r.relaunch.tolist() == [False, False]
    advance_clocks(r, 1 / 30)  # 0.517 >= 0.5
    due_relaunch(r, EP)
    assert r.relaunch.tolist() == [True, False]


def test_truncation_at_time_limit():
    r = _rally(2)
    r.episode_steps[:] = torch.tensor([599, 600])  # 20 s at 30 Hz = 600 control steps
    term, trunc, winner = outcome(r, EP)
    assert term.tolist() == [False, False] and trunc.tolist() == [False, True] and winner.tolist() == [-1, -1]
    r.end_point(torch.tensor([False, True]), torch.tensor([0, 0]), "missed")
    term, trunc, winner = outcome(r, EP)
    assert term.tolist() == [False, True] and trunc.tolist() == [False, False] and winner.tolist() == [-1, 1]
