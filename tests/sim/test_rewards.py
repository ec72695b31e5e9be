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


# --- the "return" formula -------------------------------------------------------------------

from lma_core.sim.env_config import ReturnShaping  # noqa: E402
from lma_core.sim.rewards import return_reward  # noqa: E402


def test_return_reward_pays_only_valid_shots():
    sh = ReturnShaping()  # Eq. 5's weights, post 2, exp(-d/1 m), bonus 1 within 0.1 m, max 2 contacts
    n_c = torch.tensor([0, 1, 1, 1, 3, 1])
    n_l = torch.tensor([0, 0, 0, 1, 0, 0])
    n_o = torch.tensor([0, 1, 1, 1, 0, 0])
    d_br = t(0.5, 9.0, 9.0, 9.0, 9.0, 9.0)
    d_st = t(0.5, 0.0, 0.0, 0.0, 0.0, 0.5)
    n_z = t(0.2, 0.0, 0.0, 0.0, 0.0, 0.0)
    d_lt = t(0.0, 2.0, 2.0, 0.05, 0.0, 1.0)
    valid = torch.tensor([False, True, False, True, True, True])
    r = return_reward(sh, n_c=n_c, n_l=n_l, n_o=n_o, d_br=d_br, d_st=d_st, d_lt=d_lt, n_z=n_z, valid=valid)
    # 0: before the hit (valid does not matter): exp(-4*0.25 - 4*0.25 - 0.2) = exp(-2.2)
    # 1: a live shot 2 m off: 1 * (2 + exp(-2) + N_o 1) = 3 + e^-2   (Eq. 5 would give 3 + exp(-16))
    # 2: the same ball struck away from the opponent: nothing
    # 3: landed 5 cm from the target: 2 + exp(-0.05) + 1 + bonus 1
    # 4: a third racket contact: no longer a valid shot
    # 5: live, 0.5 m from p_self*: exp(-4*0.25) * (2 + exp(-1))
    expected = t(math.exp(-2.2), 3 + math.exp(-2), 0.0, 4 + math.exp(-0.05), 0.0, math.exp(-1) * (2 + math.exp(-1)))
    torch.testing.assert_close(r, expected, atol=1e-9, rtol=0)


def test_return_reward_has_an_aiming_slope_at_two_metres():
    sh = ReturnShaping()
    one = torch.tensor([1])
    r = lambda d: return_reward(sh, n_c=one, n_l=one * 0, n_o=one * 0, d_br=t(1.0), d_st=t(0.0),  # noqa: E731
                                d_lt=t(d), n_z=t(0.0), valid=torch.tensor([True])).item()
    # d/dd exp(-d) at 2 m = -e^-2 = -0.135 per metre; Eq. 5's exp(-4 d^2) there: -16 e^-16 ~ -2e-6
    assert (r(1.9) - r(2.1)) / 0.2 == pytest.approx(math.exp(-2), rel=0.01)



def test_return_reward_landing_weight_scales_only_the_aiming_term():
    sh = ReturnShaping(landing_weight=6.0)
    one = torch.tensor([1])
    r = lambda d: return_reward(sh, n_c=one, n_l=one * 0, n_o=one * 0, d_br=t(1.0), d_st=t(0.0),  # noqa: E731
                                d_lt=t(d), n_z=t(0.0), valid=torch.tensor([True])).item()
    # 2 + 6 exp(-d): the constant stays 2, the slope at 2 m is six times e^-2
    assert r(0.0) == pytest.approx(8.0)
    assert r(50.0) == pytest.approx(2.0)
    assert (r(1.9) - r(2.1)) / 0.2 == pytest.approx(6 * math.exp(-2), rel=0.01)

def test_task_reward_needs_the_validity_mask_for_return():
    args = dict(n_c=torch.tensor([1]), n_l=torch.tensor([0]), n_o=torch.tensor([0]), d_br=t(0.5), d_st=t(0.0),
                d_lt=t(0.0), n_z=t(0.0), z_b=t(1.0))
    with pytest.raises(ValueError, match="validity"):
        task_reward(RewardConfig(formula="return"), **args)
    # valid shot on the target: 2 + exp(0) + 0 = 3 (no landing yet: no bonus)
    assert task_reward(RewardConfig(formula="return"), **args, valid=torch.tensor([True])).item() == pytest.approx(3.0)


def _struck(direction: float):
    """A task world with a still scripted racket at (-1.6, 0, 1): the ball comes at its face and
    rebounds. ``direction`` +1: the face looks toward the opponent (+x), so the ball leaves toward
    them; -1: the face looks at the player's own end and the ball rebounds there."""
    from lma_core.sim.sport import load_sport
    from lma_core.sim.vec_env import SportVecEnv

    env = SportVecEnv(load_sport("table_tennis"), 1, 1, mode="task", players="kinematic_racket", seed=0, num_threads=1)
    env.reset()
    st = env.backend.state()
    q, v = st.qpos.clone(), st.qvel.clone()
    pl, ix = env.index.players[0], env.index
    c = [-1.6, 0.0, 1.0]
    s2 = math.sqrt(0.5)
    quat = [s2, 0, s2, 0] if direction > 0 else [s2, 0, -s2, 0]  # face normal (local z) along +x / -x
    q[0, pl.qpos] = torch.tensor([*c, *quat], dtype=q.dtype)
    v[0, pl.qvel] = 0.0
    q[0, ix.ball_qpos] = torch.tensor([c[0] + direction * 0.15, c[1], c[2] + 0.01, 1, 0, 0, 0], dtype=q.dtype)
    v[0, ix.ball_qvel] = torch.tensor([-direction * 4.0, 0, 0.3, 0, 0, 0], dtype=v.dtype)
    env.backend.write_state(torch.arange(1), q, v)
    env._read(env.backend.state())
    hold = torch.tensor([*c, *quat, 0, 0, 0, 0, 0, 0], dtype=torch.float32).view(1, 1, 13)
    steps, hit = [], False
    for _ in range(4):
        _, r, term, trunc, info = env.step(hold)
        hit |= bool(info["events"].hit[0, 0])
        steps.append({k: float(v[0, 0]) for k, v in info["reward_terms"].items()} | {"n_c": int(info["n_c"][0, 0])})
        if bool(term[0] or trunc[0]):
            break
    return hit, steps, env


def test_a_ball_struck_toward_the_opponent_earns_the_post_hit_terms():
    hit, steps, env = _struck(+1.0)
    assert hit and bool(env.shot_solid[0, 0])
    last = steps[-1]
    assert last["n_c"] == 1
    # a live shot: exp(-4 d_st^2) * (2 + w exp(-d_lt / 1 m) + N_o 0), w from the preset
    w = env.reward_cfg.shaping.landing_weight
    want = math.exp(-4 * last["d_st"] ** 2) * (2 + w * math.exp(-last["d_lt"]))
    assert last["task"] == pytest.approx(want, rel=1e-5) and last["task"] > 0


def test_a_ball_struck_away_from_the_opponent_earns_no_post_hit_bonus():
    hit, steps, env = _struck(-1.0)
    assert hit and steps[-1]["n_c"] == 1
    assert steps[-1]["task"] == 0.0  # N_c > 0 but the ball flies to the player's own end


def test_a_rim_touch_is_not_a_solid_face_contact():
    """The ball passing the face edge-on (velocity in the face plane after the touch): |cos| < 0.5."""
    from lma_core.sim.sport import load_sport
    from lma_core.sim.vec_env import SportVecEnv

    env = SportVecEnv(load_sport("table_tennis"), 2, 1, mode="task", players="kinematic_racket", seed=0, num_threads=1)
    env.reset()
    s = dict(env._state)
    s2 = math.sqrt(0.5)
    s["racket_quat"] = torch.tensor([[[s2, 0.0, s2, 0.0]], [[s2, 0.0, s2, 0.0]]])  # face normal along +x
    s["racket_linvel"] = torch.zeros(2, 1, 3)
    # world 0: the ball leaves along the normal (cos 1); world 1: along the face plane (cos 0.1)
    s["ball_vel"] = torch.tensor([[3.0, 0.0, 0.0], [0.3, 0.0, 3.0]])
    env._note_hits(torch.tensor([[True], [True]]), s)
    assert env.shot_solid[:, 0].tolist() == [True, False]


def test_intercept_term_pays_before_the_hit_only_and_needs_d_bp():
    sh = ReturnShaping(intercept_weight=1.0, intercept_k=10.0)
    n_c, zero = torch.tensor([0, 0, 1]), torch.tensor([0, 0, 0])
    args = dict(n_c=n_c, n_l=zero, n_o=zero, d_br=t(2.0, 2.0, 9.0), d_st=t(0.0, 0.0, 0.0), d_lt=t(0.0, 0.0, 0.0),
                n_z=t(0.0, 0.0, 0.0), valid=torch.tensor([True, True, True]))
    r = return_reward(sh, **args, d_bp=t(0.0, 0.3, 0.0))
    off = return_reward(ReturnShaping(), **args)
    # before the hit: exp(-4 * 4) + exp(-10 d_bp^2); after it the post-hit terms are untouched
    torch.testing.assert_close(r - off, t(1.0, math.exp(-0.9), 0.0), atol=1e-9, rtol=0)
    with pytest.raises(ValueError, match="d_bp"):
        return_reward(sh, **args)


def test_intercept_distance_in_the_env_follows_the_balls_predicted_path():
    """A still racket on the path of a machine ball: d_bp falls to ~0 as the ball comes; beside it, it stays 0.3 m."""
    from lma_core.sim.ball import predict_crossing_bounced
    from lma_core.sim.sport import load_sport
    from lma_core.sim.vec_env import SportVecEnv

    pre = load_sport("table_tennis", ["reward.shaping.intercept_weight=1.0"])
    env = SportVecEnv(pre, 2, 1, mode="task", players="kinematic_racket", seed=0, num_threads=1)
    env.reset()
    s = env._state
    court = env._intercept_court
    assert court.tangential_restitution == pytest.approx(0.6)
    x_plane = torch.full((2, 1), -1.4)  # where the tossed first ball is met (it bounces again before -1.8)
    pos, vel = s["ball_pos"].unsqueeze(1).expand(2, 1, 3), s["ball_vel"].unsqueeze(1).expand(2, 1, 3)
    cross, ok = predict_crossing_bounced(court, pos, vel, x_plane)
    assert ok.all()
    racket = cross.clone()
    racket[1, 0, 1] += 0.3  # world 1: 0.3 m to the side of the path
    s = dict(s, racket_pos=racket)
    d_bp = env._path_distance(s, torch.full((2, 1), 9.0))
    torch.testing.assert_close(d_bp[:, 0], torch.tensor([0.0, 0.3]), atol=1e-5, rtol=0)
    away = dict(s, ball_vel=-s["ball_vel"])  # flying away from the plane: falls back to d_br
    torch.testing.assert_close(env._path_distance(away, torch.full((2, 1), 9.0)), torch.full((2, 1), 9.0))


def test_intercept_term_refuses_a_court_with_air_drag():
    from lma_core.errors import ConfigError
    from lma_core.sim.sport import load_sport
    from lma_core.sim.vec_env import SportVecEnv

    pre = load_sport("table_tennis", ["reward.shaping.intercept_weight=1.0", "scene.ball.drag_coefficient=0.45"])
    with pytest.raises(ConfigError, match="drag"):
        SportVecEnv(pre, 1, 1, mode="task", players="kinematic_racket", seed=0, num_threads=1)
