"""Every ball event from constructed contact streams (no physics): hits, landings, net, out,
second bounce, body touches, ordering inside a step, counter resets, machine faults."""

from __future__ import annotations

import torch

from lma_core.sim.ball import Court
from lma_core.sim.constants import CONTACT_KINDS
from lma_core.sim.env_config import EpisodeConfig
from lma_core.sim.events import MACHINE, REASON, Rally

TT = Court(half_length=1.37, half_width=0.7625, surface_z=0.76, net_top=0.9125, ball_radius=0.02)
K = len(CONTACT_KINDS)


def _rally(n: int = 1, p: int = 2, receiver: int = 0, **ep) -> Rally:
    r = Rally(n, p, TT, EpisodeConfig(**ep), torch.device("cpu"), substep_dt=1 / 120)
    r.new_episode(torch.ones(n, dtype=torch.bool), torch.full((n,), receiver))
    return r


def _step(r: Rally, *events: tuple[str, tuple[float, float, float], int], n: int = 1, world: int = 0):
    """One control step whose contacts are ``(kind, position, substep)`` in world ``world``."""
    c = torch.zeros(n, K, dtype=torch.bool)
    pos = torch.zeros(n, K, 3)
    sub = torch.full((n, K), -1)
    for kind, xyz, s in events:
        k = CONTACT_KINDS.index(kind)
        c[world, k], pos[world, k], sub[world, k] = True, torch.tensor(xyz), s
    ev = r.process(c, pos, sub)
    r.episode_time += 1 / 30
    r.shot_time += 1 / 30
    r.land_time += 1 / 30
    return ev


P0_HALF = (-0.8, 0.1, 0.76)
P1_HALF = (0.8, -0.2, 0.76)


def test_machine_ball_then_a_full_exchange():
    r = _rally(receiver=0)
    ev = _step(r, ("surface", P0_HALF, 2))  # machine ball lands in player 0's half: legal bounce
    assert ev.landed[0].tolist() == [True, False] and r.bounced[0] and not r.over[0]
    assert r.n_l.tolist() == [[0, 0]]  # a machine ball credits nobody
    ev = _step(r, ("racket_0", (-2.0, 0.1, 0.9), 1))  # player 0 returns it
    assert ev.hit[0].tolist() == [True, False] and ev.stroke[0].tolist() == [True, False]
    assert r.striker[0] == 0 and r.target_side[0] == 1 and not r.bounced[0] and r.hits[0] == 1
    assert r.n_c.tolist() == [[1, 0]]
    assert abs(ev.hit_time[0, 0].item() - (1 / 30 + 1 / 120)) < 1e-6  # second step, substep 1
    torch.testing.assert_close(ev.hit_pos[0, 0], torch.tensor([-2.0, 0.1, 0.9]))
    ev = _step(r, ("surface", P1_HALF, 0))  # lands in player 1's half: success for player 0
    assert ev.returned[0].tolist() == [True, False]
    assert r.n_l.tolist() == [[1, 0]] and r.n_o.tolist() == [[1, 0]]
    torch.testing.assert_close(r.landing_pos[0], torch.tensor(P1_HALF))
    _step(r, ("racket_1", (2.0, 0.0, 0.9), 3))  # player 1 returns: player 0's counters reset
    assert r.n_c.tolist() == [[0, 1]] and r.n_l.tolist() == [[0, 0]] and r.n_o.tolist() == [[1, 0]]
    assert r.striker[0] == 1 and r.target_side[0] == 0 and r.hits[0] == 2 and not r.over.any()


def test_a_bounce_straddling_the_step_boundary_counts_once():
    r = _rally(receiver=0)
    _step(r, ("surface", P0_HALF, 3))  # touch starts in the last substep...
    ev = _step(r, ("surface", (-0.79, 0.1, 0.76), 0))  # ...and still holds at substep 0
    assert not ev.second_bounce[0] and not r.over[0] and not ev.landed.any()
    ev = _step(r, ("surface", (-1.2, 0.1, 0.76), 0))  # contact again after a contact-held step: still held
    assert not r.over[0]
    _step(r)
    ev = _step(r, ("surface", (-1.2, 0.1, 0.76), 0))  # after a contact-free step it is a new bounce
    assert ev.second_bounce[0] and r.reason[0] == REASON["missed"]


def test_second_bounce_is_the_receivers_miss():
    r = _rally(receiver=0)
    _step(r, ("surface", P0_HALF, 0))
    ev = _step(r, ("surface", (-1.2, 0.0, 0.76), 2))
    assert ev.second_bounce[0] and r.over[0] and r.fault[0].tolist() == [True, False]
    assert r.reason[0] == REASON["missed"]


def test_both_bounces_in_one_step_are_ordered_by_substep():
    r = _rally(receiver=0)
    # floor (substep 3) after the table (substep 1): legal bounce, then the ball drops past: a miss
    _step(r, ("floor", (-3.0, 0.0, 0.0), 3), ("surface", P0_HALF, 1))
    assert r.over[0] and r.fault[0].tolist() == [True, False] and r.reason[0] == REASON["missed"]
    # the same two contacts in the other order: the machine ball went straight to the floor = out
    r = _rally(receiver=0)
    _step(r, ("floor", (-3.0, 0.0, 0.0), 0), ("surface", P0_HALF, 2))
    assert r.relaunch[0] and not r.over[0]  # a failed machine ball is nobody's fault


def test_out_of_bounds_landing_and_floor_are_the_strikers_fault():
    r = _rally(receiver=0)
    _step(r, ("surface", P0_HALF, 0))
    _step(r, ("racket_0", (-2.0, 0.0, 0.9), 0))
    ev = _step(r, ("floor", (3.0, 0.3, 0.0), 1))  # player 0's return flies long onto the floor
    assert ev.out[0] and r.over[0] and r.fault[0].tolist() == [True, False] and r.reason[0] == REASON["out"]


def test_landing_on_own_side_after_the_net_is_a_fault():
    r = _rally(receiver=1)
    _step(r, ("surface", (0.9, 0.0, 0.76), 0))
    _step(r, ("racket_1", (2.0, 0.0, 0.9), 0))
    ev = _step(r, ("net", (0.0, 0.1, 0.9), 0), ("surface", (0.3, 0.1, 0.76), 2))  # clips the net, falls back
    assert ev.net[0] and r.over[0] and r.fault[0].tolist() == [False, True] and r.reason[0] == REASON["own_side"]


def test_net_touch_that_lands_in_is_a_let_in_play():
    r = _rally(receiver=1)
    _step(r, ("surface", (0.9, 0.0, 0.76), 0))
    _step(r, ("racket_1", (2.0, 0.0, 0.9), 0))
    ev = _step(r, ("net", (0.0, 0.1, 0.9), 0), ("surface", P0_HALF, 3))
    assert ev.net[0] and not r.over[0] and r.bounced[0] and ev.returned[0].tolist() == [False, True]


def test_ball_touching_a_body_is_that_players_fault():
    r = _rally(receiver=0)
    ev = _step(r, ("body_1", (1.5, 0.0, 1.0), 0))
    assert ev.body[0].tolist() == [False, True] and r.fault[0].tolist() == [False, True]
    assert r.reason[0] == REASON["body"]


def test_touching_someone_elses_ball_and_carries():
    r = _rally(receiver=0)
    _step(r, ("racket_1", (1.0, 0.0, 1.0), 0))  # player 1 touches the machine ball meant for player 0
    assert r.fault[0].tolist() == [False, True] and r.reason[0] == REASON["wrong_player"]
    r = _rally(receiver=0)
    _step(r, ("surface", P0_HALF, 0))
    _step(r, ("racket_0", (-2.0, 0.0, 0.9), 0))
    ev = _step(r, ("racket_0", (-2.0, 0.0, 0.9), 0))  # contact continues into the next step: same hit
    assert not ev.hit[0].any() and r.n_c.tolist() == [[1, 0]]
    _step(r)
    ev = _step(r, ("racket_0", (-1.9, 0.0, 0.9), 0))  # a second touch on the way out: a carry, no fault
    assert ev.hit[0, 0] and not ev.stroke[0, 0] and r.n_c.tolist() == [[2, 0]] and not r.over[0]


def test_volley_rule_is_optional():
    for rule, fault in ((False, False), (True, True)):
        r = _rally(receiver=0, volley_is_fault=rule)
        _step(r, ("racket_0", (-2.0, 0.0, 1.0), 0))  # hit before the ball bounced
        assert bool(r.over[0]) is fault


def test_task_mode_returns_go_to_the_machine():
    r = _rally(p=1, receiver=0)
    _step(r, ("surface", P0_HALF, 0))
    _step(r, ("racket_0", (-2.0, 0.0, 0.9), 0))
    assert r.receiver()[0] == MACHINE
    ev = _step(r, ("surface", P1_HALF, 0))
    assert ev.returned[0].tolist() == [True] and r.n_o.tolist() == [[1]]
    _step(r)
    _step(r, ("surface", (1.2, 0.0, 0.76), 1))  # the machine's half never "misses": relaunch
    assert r.relaunch[0] and not r.over[0]
    # a new machine ball resets the receiver's N_c, N_l but not N_o
    r.new_ball(torch.tensor([True]), torch.tensor([0]))
    assert r.n_c.tolist() == [[0]] and r.n_l.tolist() == [[0]] and r.n_o.tolist() == [[1]]
    # racket_1 / body_1 contacts do not exist with one player
    _step(r, ("body_1", (1.0, 0.0, 1.0), 0))
    assert not r.over[0]


def test_worlds_are_independent_and_events_past_the_limit_are_dropped():
    r = _rally(n=3, receiver=0, max_events_per_step=1)
    ev = _step(r, ("surface", P0_HALF, 0), ("net", (0.0, 0.0, 0.9), 1), n=3, world=1)
    assert ev.landed[:, 0].tolist() == [False, True, False] and ev.dropped.tolist() == [0, 1, 0]
    assert r.bounced.tolist() == [False, True, False] and not ev.net.any()
