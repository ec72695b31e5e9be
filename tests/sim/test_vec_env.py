"""SportVecEnv with the MuJoCo backend: shapes, determinism, auto-reset, unstable worlds,
time limits, shot targets and the match reward."""

from __future__ import annotations

import math

import pytest
import torch

from lma_core.errors import ConfigError
from lma_core.sim.events import REASON
from lma_core.sim.scripted import ScriptedPlayer, scripted_actions
from lma_core.sim.sport import load_sport
from lma_core.sim.vec_env import SportVecEnv


def _random_actions(gen: torch.Generator, n: int, p: int) -> torch.Tensor:
    return 0.3 * torch.randn(n, p, 69, generator=gen)


@pytest.mark.parametrize("sport,mode,p,hist", [("table_tennis", "task", 1, 1), ("tennis", "rally", 2, 4)])
def test_shapes_and_finite(sport, mode, p, hist):
    env = SportVecEnv(sport, 3, p, mode, seed=0, opp_history=hist)
    obs = env.reset()
    assert obs["s_t"].shape == (3, p, 358) and obs["s_g"].shape == (3, p, 15) and obs["s_mi"].shape == (3, p, 6 * hist)
    obs, r, term, trunc, info = env.step(torch.zeros(3, p, 69))
    assert r.shape == (3, p) and term.shape == (3,) and trunc.shape == (3,)
    assert all(torch.isfinite(v).all() for v in obs.values()) and torch.isfinite(r).all()
    assert r.dtype == torch.float32 and obs["s_t"].dtype == torch.float32
    if p == 1:
        assert (obs["s_mi"] == 0).all()  # no opponent in task mode
    else:
        # player 0 sees player 1 about 26 m ahead (tennis players stand 13 m behind the net)
        assert obs["s_mi"][0, 0, 0] > 20 and abs(obs["s_mi"][0, 0, 1]) < 1
    with pytest.raises(ConfigError, match="actions"):
        env.step(torch.zeros(3, p, 68))
    env.close()


def test_mode_and_player_count_are_checked():
    with pytest.raises(ConfigError, match="needs 2 player"):
        SportVecEnv("table_tennis", 1, 1, "rally")
    with pytest.raises(ConfigError, match="mode"):
        SportVecEnv("table_tennis", 1, 1, "volley")


def _rollout(seed: int, steps: int = 25):
    env = SportVecEnv("table_tennis", 3, 2, "match", seed=seed)
    gen = torch.Generator().manual_seed(123)
    out = [env.reset()["s_g"].clone()]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(_random_actions(gen, 3, 2))
        out += [obs["s_t"].clone(), obs["s_g"].clone(), r.clone(), term.clone(), env.ball_target.clone()]
    env.close()
    return out


def test_same_seed_same_trajectory():
    a, b, c = _rollout(5), _rollout(5), _rollout(6)
    assert all(torch.equal(x, y) for x, y in zip(a, b))
    assert not all(torch.equal(x, y) for x, y in zip(a, c))  # the seed drives launches and targets


def _parked(env: SportVecEnv) -> torch.Tensor:
    """Kinematic rackets held still far from play (the ball is always missed)."""
    n, p = env.num_worlds, env.num_players
    a = torch.zeros(n, p, 13)
    a[..., 0] = torch.tensor([-8.0, 8.0][:p])
    a[..., 2] = 3.0
    a[..., 3] = 1.0
    return a


def test_missed_ball_terminates_and_auto_resets():
    pre = load_sport("table_tennis")
    env = SportVecEnv(pre, 2, 1, "task", players="kinematic_racket", seed=1)
    env.reset()
    done_at = None
    for i in range(90):
        obs, r, term, trunc, info = env.step(_parked(env))
        if term.any():
            done_at = i
            break
    assert done_at is not None, "a ball nobody hits must end the episode"
    w = int(term.nonzero()[0])
    assert info["reason"][w] in (REASON["missed"], REASON["out_of_play"])
    assert "final_obs" in info and info["final_obs"]["s_g"].shape == obs["s_g"].shape
    # the returned observation is the new episode's: a fresh ball flying toward player 0
    assert env.rally.episode_time[w] == 0 and env.rally.hits[w] == 0
    assert env.rally.striker[w] == -1 and env.rally.target_side[w] == 0
    assert not torch.equal(info["final_obs"]["s_g"][w], obs["s_g"][w])
    env.close()


def test_ball_tossed_away_is_the_machines_then_a_real_ball_follows():
    # every episode opens with the toss flying into the machine's half (LaunchConfig.first_away_share)
    pre = load_sport("table_tennis", ["launch.first_toss_share=0.0", "launch.first_away_share=1.0"])
    env = SportVecEnv(pre, 2, 1, "task", players="kinematic_racket", seed=2)
    env.reset()
    assert (env.rally.target_side == 1).all() and (env.rally.receiver() == -1).all()
    assert (env._state["ball_vel"][:, 0] > 0).all()
    relaunch_at, r_before = None, []
    for i in range(60):
        _, r, term, trunc, info = env.step(_parked(env))
        assert not (term | trunc).any(), "a ball tossed away is nobody's fault"
        if info["relaunch"][0]:
            relaunch_at = i
            break
        r_before.append(float(r[0, 0]))
    assert relaunch_at is not None
    # it bounced in the machine's half, and the machine played 0.5 s after: ~0.36 s fall + 0.5 s
    assert 0.75 <= (relaunch_at + 1) * env.dt <= 1.0
    assert (env.rally.target_side == 0).all() and (env._state["ball_vel"][:, 0] < 0).all()
    assert env.rally.hits.sum() == 0 and max(r_before) < 0.5  # no reward for a ball that is not yours
    env.close()
    # two-player points open with the serve whatever the setting says
    env2 = SportVecEnv(pre, 2, 2, "rally", players="kinematic_racket", seed=2)
    env2.reset()
    assert env2.launch_cfg.first_away_share == 0.0 and (env2.rally.target_side == env2.rally.receiver()).all()
    env2.close()


def test_time_limit_truncates():
    pre = load_sport("table_tennis", ["episode.max_episode_s=0.2", "episode.max_shot_s=5.0"])
    env = SportVecEnv(pre, 2, 1, "task", players="kinematic_racket", seed=0)
    env.reset()
    flags = []
    for _ in range(7):
        _, _, term, trunc, _ = env.step(_parked(env))
        flags.append((bool(term[0]), bool(trunc[0])))
    # 0.2 s at 30 Hz: the 6th step reaches it (6 * 1/30 = 0.2)
    assert flags[:5] == [(False, False)] * 5 and flags[5] == (False, True) and flags[6] == (False, False)
    env.close()


def test_unstable_world_is_reset_and_counted():
    env = SportVecEnv("table_tennis", 3, 1, "task", seed=0)
    env.reset()
    st = env.backend.state()
    qpos, qvel = st.qpos[1:2].clone(), st.qvel[1:2].clone()
    qvel[0, 10] = float("nan")
    env.backend.write_state(torch.tensor([1]), qpos, qvel)
    obs, r, term, trunc, info = env.step(torch.zeros(3, 1, 69))
    assert info["unstable"].tolist() == [False, True, False] and info["unstable_resets"] == 1
    assert trunc[1] and not term[1] and r[1, 0] == 0
    assert all(torch.isfinite(v).all() for v in obs.values())
    assert all(torch.isfinite(v).all() for v in info["final_obs"].values())
    obs, r, term, trunc, info = env.step(torch.zeros(3, 1, 69))
    assert not info["unstable"].any() and info["unstable_resets"] == 1
    env.close()


def test_queued_targets_direct_the_shots():
    pre = load_sport("table_tennis", ["episode.max_episode_s=60"])
    env = SportVecEnv(pre, 2, 2, "rally", players="kinematic_racket", seed=3)
    players = [ScriptedPlayer(pre, 0), ScriptedPlayer(pre, 1)]
    env.reset()
    wanted = torch.tensor([[0.9, 0.3], [0.7, -0.3], [0.8, 0.0]])  # player 0 aims into x > 0
    env.queue_ball_targets([0, 1], 0, wanted.expand(2, 3, 2))
    used, pairs, aim = [], [], None
    for _ in range(400):
        a = scripted_actions(players, env.backend.state(), env.ball_target, env.index)
        _, _, _, _, info = env.step(a.float())
        ev = info["events"]
        if ev.stroke[0, 1]:  # player 1 returned: player 0 got its next target
            used.append(env.ball_target[0, 0, :2].clone())
        if ev.stroke[0, 0]:
            aim = env.ball_target[0, 0, :2].clone()
        if ev.returned[0, 0] and aim is not None:
            pairs.append((aim, ev.land_pos[0, :2].clone()))
        if len(used) >= 3 and len(pairs) >= 4:
            break
    assert torch.allclose(torch.stack(used[:3]), wanted)
    assert env.queue_len[0, 0] == 0  # queue used up: random targets again
    # the scripted returns land near where they were aimed (table tennis: within ~0.3 m)
    err = torch.stack([(a - b).norm() for a, b in pairs])
    assert err.max() < 0.35, err
    env.set_ball_target([1], 1, torch.tensor([-0.5, 0.2]))
    assert env.ball_target[1, 1].tolist() == pytest.approx([-0.5, 0.2, 0.76])
    env.close()


def test_match_point_pays_the_winner():
    pre = load_sport("table_tennis", ["episode.first_receiver=player_1"])
    env = SportVecEnv(pre, 1, 2, "match", players="kinematic_racket", seed=0)
    scripted = ScriptedPlayer(pre, 1)
    env.reset()
    for _ in range(200):
        a = _parked(env)
        a[:, 1] = scripted.act(env.backend.state(), env.ball_target[:, 1], env.index).float()
        _, r, term, _, info = env.step(a)
        if term[0]:
            break
    assert term[0] and info["winner"][0] == 1  # player 0 never hits: player 1 wins the point
    assert info["reward_terms"]["match"][0].tolist() == [-100.0, 100.0]
    assert r[0, 1] - r[0, 0] == pytest.approx(200 + (info["reward_terms"]["task"][0, 1] - info["reward_terms"]["task"][0, 0]).item())
    assert not math.isnan(r.sum().item())
    env.close()


def _throw(env: SportVecEnv, pos, vel, striker: int, target_side: int, actions=None, steps: int = 60):
    """Put the ball in flight as if ``striker`` had just hit it; run until the point ends."""
    env.reset()
    st = env.backend.state()
    qpos, qvel = st.qpos.clone(), st.qvel.clone()
    qpos[:, env.index.ball_qpos] = torch.tensor([*pos, 1.0, 0, 0, 0], dtype=qpos.dtype)
    qvel[:, env.index.ball_qvel] = torch.tensor([*vel, 0, 0, 0], dtype=qvel.dtype)
    env.backend.write_state(torch.arange(env.num_worlds), qpos, qvel)
    env.rally.striker[:] = striker
    env.rally.target_side[:] = target_side
    seen = {"net": False, "landed": torch.zeros(2, dtype=torch.bool), "body": False}
    for _ in range(steps):
        _, _, term, _, info = env.step(_parked(env) if actions is None else actions)
        ev = info["events"]
        seen["net"] |= bool(ev.net[0])
        seen["landed"] |= ev.landed[0]
        seen["body"] |= bool(ev.body[0].any())
        if term[0]:
            return info, seen
    raise AssertionError("the point never ended")


@pytest.mark.parametrize("case", ["net", "long", "missed", "wide"])
def test_events_from_real_contacts(case):
    """Constructed ball flights in the MuJoCo scenes give the right events and faults."""
    sport = "tennis" if case == "wide" else "table_tennis"
    env = SportVecEnv(sport, 1, 2, "rally", players="kinematic_racket", seed=0)
    if case == "wide":  # a tennis ball lands beside the singles side line: the contact point is out
        info, seen = _throw(env, (-5.0, 0.0, 1.5), (10.0, 6.0, 2.0), striker=0, target_side=1)
        assert seen["landed"][1] and info["reason"][0] == REASON["out"] and info["winner"][0] == 1
    elif case == "net":  # player 0's ball flies low into the net and drops back on its own half
        info, seen = _throw(env, (-0.3, 0.0, 0.88), (3.0, 0.0, 0.5), striker=0, target_side=1)
        assert seen["net"] and info["reason"][0] == REASON["own_side"] and info["winner"][0] == 1
    elif case == "long":  # player 0's ball flies over the far end line without touching the table
        info, seen = _throw(env, (-1.0, 0.0, 1.0), (6.0, 0.0, 2.0), striker=0, target_side=1)
        # it drops below the table plane (out of play) before it reaches the floor: player 0's fault
        assert not seen["landed"].any() and info["reason"][0] == REASON["out_of_play"] and info["winner"][0] == 1
    else:  # a good ball lands in player 1's half; player 1 (parked) never touches it
        info, seen = _throw(env, (-1.0, 0.0, 1.1), (3.5, 0.0, 0.8), striker=0, target_side=1)
        assert seen["landed"][1] and info["n_o"][0, 0] == 1
        assert info["reason"][0] == REASON["missed"] and info["winner"][0] == 0
    env.close()


def test_ball_on_a_body_is_a_fault():
    env = SportVecEnv("table_tennis", 1, 1, "task", seed=0)
    env.reset()
    pelvis = env.backend.state().body_pos[0, 0, 0]
    start = (float(pelvis[0]) + 0.6, float(pelvis[1]), float(pelvis[2]) + 0.25)
    info, seen = _throw(env, start, (-4.0, 0.0, 0.5), striker=-1, target_side=0, actions=torch.zeros(1, 1, 69))
    assert seen["body"] and info["reason"][0] == REASON["body"]
    env.close()


def test_style_reward_is_mixed_in():
    calls = []

    def style(*, state, obs):
        calls.append(obs["s_t"].shape)
        return torch.full((obs["s_t"].shape[0], obs["s_t"].shape[1]), 2.0)

    env = SportVecEnv("tennis", 2, 1, "task", seed=0, style_reward=style)
    env.reset()
    _, r, _, _, info = env.step(torch.zeros(2, 1, 69))
    # tennis preset: 0.5 r_g + 0.5 r_style
    torch.testing.assert_close(r, 0.5 * info["reward_terms"]["task"] + 0.5 * 2.0)
    assert calls == [(2, 1, 358)]
    env.close()


def test_bench_replays_the_same_physics():
    from lma_core.sim.bench_env import env_rate

    row = env_rate("table_tennis", 2, 2, 1, seconds=0.0, block=5)
    assert row["replay_identical"] and row["steps"] == 10 and 0 < row["physics_share"] <= 1
    assert row["env_world_steps_per_s"] > 0 and row["ceiling_world_steps_per_s"] > 0
