"""Eq. 5 / Eq. 6 and the reward mix on hand-computed states (arithmetic in the comments)."""

from __future__ import annotations

import math

import pytest
import torch

from lma_core.sim.env_config import RewardConfig
from lma_core.sim.rewards import (
    combine, match_reward, racket_normal_z, table_tennis_reward, task_reward, tennis_reward,
)


def t(*v):
    return torch.tensor(v, dtype=torch.float64)


def test_eq5_table_tennis():
    n_c = torch.tensor([0, 1, 2, 0])
    n_o = torch.tensor([5, 2, 0, 0])
    d_br = t(0.5, 9.0, 9.0, 0.0)
    d_st = t(0.25, 0.5, 0.0, 0.0)
    n_z = t(0.3, 1.0, 1.0, 0.0)
    d_lt = t(0.0, 0.5, 0.005, 0.0)
    r = table_tennis_reward(n_c, d_br, d_st, n_z, d_lt, n_o)
    # 0: before the hit: exp(-4*0.25 - 4*0.0625 - 0.3) = exp(-1.55); N_o and d_lt do not count
    # 1: after: exp(-4*0.25) * (exp(-4*0.25) + 2 + 2) = e^-1 * (e^-1 + 4) = 1.4715178 + 0.1353353
    # 2: after, landing within 1 cm: 1 * (exp(-4*0.005^2) + 2 + 0) + 1 = exp(-1e-4) + 3
    # 3: ball on the racket, pelvis on target, face vertical: exp(0) = 1
    expected = t(math.exp(-1.55), 1.4715178 + 0.1353353, math.exp(-1e-4) + 3, 1.0)
    torch.testing.assert_close(r, expected, atol=1e-6, rtol=0)


def test_eq6_tennis():
    n_c = torch.tensor([0, 1, 1, 1, 0])
    n_l = torch.tensor([0, 0, 1, 1, 0])
    d_br = t(1.0, 5.0, 5.0, 5.0, 0.0)
    d_st = t(0.5, 0.0, 0.0, 0.0, 1.0)
    d_lt = t(3.0, 1.0, 0.05, 0.05, 0.0)
    z_b = t(1.0, 2.0, 2.0, 3.5, 1.0)
    r = tennis_reward(n_c, n_l, d_br, d_st, d_lt, z_b)
    # 0: exp(-1 - 2*0.25) = exp(-1.5)
    # 1: hit, not landed, low: exp(-1) * (exp(0) + 0.1) = 1.1 e^-1
    # 2: hit, landed 5 cm from target, low: exp(-0.0025)*1.1 + 1.1 + 1.1
    # 3: as 2 but the ball is above 3 m: only the d_lt < 0.1 term: 1.1
    # 4: before the hit, ball on the racket, 1 m from target: exp(-0 - 2) = e^-2
    expected = t(math.exp(-1.5), 1.1 * math.exp(-1), 1.1 * math.exp(-0.0025) + 2.2, 1.1, math.exp(-2))
    torch.testing.assert_close(r, expected, atol=1e-9, rtol=0)


def test_task_reward_dispatches_on_formula():
    args = dict(n_c=torch.tensor([0]), n_l=torch.tensor([0]), n_o=torch.tensor([0]), d_br=t(0.5), d_st=t(0.5),
                d_lt=t(0.0), n_z=t(0.0), z_b=t(1.0))
    # Eq. 5: exp(-1 - 1 - 0); Eq. 6: exp(-0.25 - 0.5)
    assert task_reward(RewardConfig(formula="table_tennis"), **args).item() == pytest.approx(math.exp(-2))
    assert task_reward(RewardConfig(formula="tennis"), **args).item() == pytest.approx(math.exp(-0.75))


def test_match_and_style_mix():
    cfg = RewardConfig(match_win=100.0, match_loss=-100.0, task_weight=0.5, style_weight=0.5)
    m = match_reward(cfg, torch.tensor([1, -1, 0]), 2)
    assert m.tolist() == [[-100.0, 100.0], [0.0, 0.0], [100.0, -100.0]]
    r_g = torch.tensor([[2.0, 1.0]])
    assert combine(cfg, r_g).tolist() == [[2.0, 1.0]]  # rally: r_g
    assert combine(cfg, r_g, r_match=torch.tensor([[100.0, -100.0]])).tolist() == [[102.0, -99.0]]
    # style plugged in: 0.5 * 2 + 0.5 * 4 = 3, 0.5 * 1 + 0.5 * 0 = 0.5
    assert combine(cfg, r_g, r_style=torch.tensor([[4.0, 0.0]])).tolist() == [[3.0, 0.5]]


def test_racket_normal_z():
    s = math.sqrt(0.5)
    q = t(1, 0, 0, 0), t(s, 0, s, 0), t(0, 1, 0, 0), t(math.cos(math.pi / 6), math.sin(math.pi / 6), 0, 0)
    # identity: normal = +z -> 1; 90 deg about y: normal along x -> 0; 180 about x: -z -> |.| = 1;
    # 60 deg about x: normal tilted 60 deg from z -> cos 60 = 0.5
    got = racket_normal_z(torch.stack(q))
    torch.testing.assert_close(got, t(1.0, 0.0, 1.0, 0.5), atol=1e-12, rtol=0)
