"""The imitation task: reward and termination by hand arithmetic, reference features'
invariances, and the env's reference-state initialisation against the simulator."""

from __future__ import annotations

import math

import pytest
import torch

from lma_core.skeleton.rotations import quat_about_axis, quat_mul, quat_rotate
from lma_core.train.tracking import BodyState, mpjpe_mm, reference_features, too_far, tracking_reward

W, K = (0.5, 0.3, 0.1, 0.1), (100.0, 10.0, 0.1, 0.1)


def _state(seed: int, n: int = 3) -> BodyState:
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(n, 24, 4, generator=g)
    return BodyState(torch.randn(n, 24, 3, generator=g), q / q.norm(dim=-1, keepdim=True),
                     torch.randn(n, 24, 3, generator=g), torch.randn(n, 24, 3, generator=g))


def test_reward_is_sum_of_weights_on_the_reference():
    s = _state(0)
    r, terms = tracking_reward(s, s, W, K)
    torch.testing.assert_close(r, torch.ones(3))  # 0.5 + 0.3 + 0.1 + 0.1


def test_reward_hand_arithmetic():
    ref = _state(1, 1)
    cur = BodyState(ref.pos + torch.tensor([0.1, 0.0, 0.0]), ref.quat.clone(), ref.linvel + torch.tensor([0.0, 0.0, 3.0]),
                    ref.angvel.clone())
    # position: per body squared error 0.01 over xyz -> mean 0.01/3; exp(-100 * 0.01/3) = exp(-1/3)
    # velocity: 9/3 = 3 -> exp(-0.1 * 3) = exp(-0.3); rotation, angular velocity exact -> 1
    r, _ = tracking_reward(cur, ref, W, K)
    expected = 0.5 * math.exp(-1 / 3) + 0.3 + 0.1 * math.exp(-0.3) + 0.1
    assert math.isclose(float(r), expected, rel_tol=1e-5)
    # a 0.5 rad rotation error on every body: exp(-10 * 0.25) on the rotation term
    half = quat_about_axis(torch.tensor(0.5), 0)
    rot = BodyState(ref.pos, quat_mul(half.expand(1, 24, 4), ref.quat), ref.linvel, ref.angvel)
    r, _ = tracking_reward(rot, ref, W, K)
    assert math.isclose(float(r), 0.5 + 0.3 * math.exp(-2.5) + 0.2, rel_tol=1e-5)


def test_termination_and_mpjpe():
    ref = torch.zeros(2, 24, 3)
    cur = ref.clone()
    cur[0, 5, 1] = 0.26  # one body 26 cm off -> terminate
    cur[1, :, 2] = 0.24  # every body 24 cm off -> keep going
    assert too_far(cur, ref, 0.25).tolist() == [True, False]
    # MPJPE: 0.26 m on one of 24 bodies -> 260/24 mm; 240 mm on all
    torch.testing.assert_close(mpjpe_mm(cur, ref), torch.tensor([260 / 24, 240.0]))


def test_reference_features_zero_differences_and_yaw_invariance():
    s = _state(2)
    f = reference_features(s, s)
    # per body: d_pos 3, d_rot 6D of identity (1,0,0 / 0,0,1), d_vel 3, d_ang 3, then the pose itself
    per = f.reshape(3, 24, 24)
    torch.testing.assert_close(per[..., :3], torch.zeros(3, 24, 3))
    torch.testing.assert_close(per[..., 3:9], torch.tensor([1.0, 0, 0, 0, 0, 1]).expand(3, 24, 6), atol=1e-5, rtol=0)
    torch.testing.assert_close(per[..., 9:15], torch.zeros(3, 24, 6))
    ref = _state(3)
    yaw = quat_about_axis(torch.tensor(0.7), 2)
    shift = torch.tensor([2.0, -1.0, 0.0])

    def turn(b: BodyState) -> BodyState:
        y = yaw.expand(b.quat.shape)
        return BodyState(quat_rotate(y, b.pos) + shift, quat_mul(y, b.quat), quat_rotate(y, b.linvel), quat_rotate(y, b.angvel))

    torch.testing.assert_close(reference_features(turn(s), turn(ref)), reference_features(s, ref), atol=2e-4, rtol=1e-4)


@pytest.fixture(scope="module")
def env_factory():
    pytest.importorskip("mujoco")
    from lma_core.train.config import TrackingEnvConfig
    from lma_core.train.tracker import make_env
    from tests.train.synthetic import SyntheticLibrary

    def make(n: int, kinds=("wave",), duration: float = 2.0, **kw):
        cfg = TrackingEnvConfig(num_envs=n, physics_threads=1, **kw)
        return make_env(cfg, n, SyntheticLibrary(kinds, duration), seed=0)

    return make


def test_reference_state_init_matches_the_simulator(env_factory):
    env = env_factory(4)
    obs = env.reset()
    assert obs.shape == (4, 358 + 576)
    cur = env._sim_state()
    ref = env._ref_state(env._ref(env.clip, env._time()))
    # qpos/qvel written from root pose + dof_pos/dof_vel: MuJoCo's FK must agree with ours
    assert float((cur.pos - ref.pos).norm(dim=-1).max()) < 1e-4
    assert float((cur.linvel - ref.linvel).norm(dim=-1).max()) < 1e-2
    assert float((cur.angvel - ref.angvel).norm(dim=-1).max()) < 1e-2


def test_clip_end_is_a_success_and_counters(env_factory):
    env = env_factory(2, kinds=("stand",), duration=0.5, action_mode="reference_residual")
    env.random_start = False
    env.reset()
    done_at = None
    for i in range(20):
        _, r, term, trunc, info = env.step(torch.zeros(2, 69))
        assert not term.any()
        if trunc.all():
            done_at = i + 1
            assert "final_obs" in info
            break
    # a 0.5 s clip at 30 Hz: frames at 0 .. 0.5 s, the last reachable target is step 15
    assert done_at == 15
    c = env.counters()
    assert c["success"] == 1.0 and c["mpjpe_mm"] < 50.0


def test_evaluate_tracking_success_and_progress(env_factory):
    from lma_core.train.tracking_env import evaluate_tracking

    env = env_factory(2, kinds=("stand", "stand"), duration=0.5, action_mode="reference_residual")
    good = evaluate_tracking(env, lambda o: torch.zeros(len(o), 69), torch.arange(2))
    assert good["success"] == 1.0 and good["progress"] == 1.0 and good["mpjpe_mm"] < 50.0
    # every PD target pi rad (knees 5) off the reference: the pose leaves the clip within frames
    bad = evaluate_tracking(env, lambda o: torch.ones(len(o), 69), torch.arange(2))
    assert bad["success"] == 0.0 and bad["progress"] < 0.5
