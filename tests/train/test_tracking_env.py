"""TrackingEnv through the generic backend path (``make_backend``) and on the env's device.

``data/tracking_env_before_device.npz`` holds what the env returned BEFORE it was made
device-aware (commit 31f37ef: MuJoCo C built directly, tensors on the CPU), for the same
synthetic clips, seed and actions: observations, rewards, done flags, final observations and the
finished-episode counters over 6 steps with resets. The device-aware env on ``cpu`` must
reproduce them. Regenerate (only after an intended change of the physics or the observation)
with ``python -m tests.train.test_tracking_env``.

On Warp's CPU device the whole env (reset by reference-state init, PD targets, observations,
rewards, terminations) must follow the MuJoCo C run within float32 tolerances (measured: 4e-5
on the observations, 3e-7 on the rewards over these 6 steps).
"""

from __future__ import annotations


from pathlib import Path

import numpy as np
import pytest
import torch

from lma_core.config.loader import from_dict
from lma_core.train.config import TrackingEnvConfig
from tests.train.synthetic import SyntheticLibrary, write_library_npz

pytest.importorskip("mujoco")

GOLDEN = Path(__file__).resolve().parent / "data" / "tracking_env_before_device.npz"
CFG = {"num_envs": 3, "physics_threads": 1, "max_episode_s": 0.1, "action_mode": "reference_residual",
       "future_frames": 2}


def _env(backend: str = "mujoco", device: str = "cpu", library=None):
    from lma_core.train.tracker import make_env

    lib = library if library is not None else SyntheticLibrary(("wave", "stand"), 1.0)
    return make_env(from_dict(TrackingEnvConfig, CFG), 3, lib, seed=7, backend=backend, device=device)


def _action(t: int) -> torch.Tensor:
    return 0.3 * torch.sin(torch.arange(3 * 69, dtype=torch.float32).reshape(3, 69) * 0.37 + t)


def _roll(env) -> dict[str, np.ndarray]:
    """Reset, then 6 steps (max_episode_s = 0.1 s: every world resets twice)."""
    out = {"obs_0": env.reset().cpu().numpy()}
    for t in range(6):
        obs, r, term, trunc, info = env.step(_action(t).to(env.device))
        out[f"obs_{t + 1}"], out[f"rew_{t + 1}"] = obs.cpu().numpy(), r.cpu().numpy()
        out[f"done_{t + 1}"] = np.stack([term.cpu().numpy(), trunc.cpu().numpy()])
        if "final_obs" in info:
            out[f"final_{t + 1}"] = info["final_obs"].cpu().numpy()
    out["counters"] = np.array([env.n_done, env.n_success, env.mpjpe_total, env.frames_total], dtype=np.float64)
    return out


def test_cpu_env_reproduces_the_observations_from_before_the_device_work():
    env = _env()
    assert env.device == torch.device("cpu") and type(env.backend).__name__ == "MujocoBackend"
    got, want = _roll(env), np.load(GOLDEN)
    assert sorted(got) == sorted(want.files)  # same steps ended episodes (final_2, final_5)
    for k in want.files:
        if k.startswith("done"):
            np.testing.assert_array_equal(got[k], want[k], err_msg=k)
        else:
            np.testing.assert_allclose(got[k], want[k], rtol=1e-5, atol=1e-5, err_msg=k)


def test_observations_of_some_worlds_are_those_rows_of_all_worlds():
    # the env observes only the worlds it reset; their rows must be what observing all gives
    env = _env()
    env.reset()
    for t in range(3):
        env.step(_action(t))
    cur = env._sim_state()
    every = env._obs(cur)
    for ids in (torch.tensor([1]), torch.tensor([0, 2]), torch.arange(3)):
        assert torch.equal(env._obs(cur, ids), every[ids])


def test_velocity_feedforward_leads_the_reference_by_the_damping_lag():
    from lma_core.sim.pd import damping_lag_vector
    from lma_core.train.tracker import make_env

    plain = _env()
    lead = make_env(from_dict(TrackingEnvConfig, {**CFG, "velocity_feedforward": 1.0}), 3,
                    SyntheticLibrary(("wave", "stand"), 1.0), seed=7)
    for e in (plain, lead):
        e.reset()
    a = _action(0)
    ref = plain._ref(plain.clip, plain._time() + plain.dt)
    lag = torch.as_tensor(damping_lag_vector(), dtype=torch.float64)
    want = plain.targets(a) + lag * ref["dof_vel"].to(torch.float64)
    torch.testing.assert_close(lead.targets(a), want, rtol=0, atol=1e-12)
    assert lead.targets(a).sub(plain.targets(a)).abs().max() > 1e-3  # the clips move: the lead is not nothing
    # the absolute action the prior is distilled to asks for the same target, also from an env
    # without the lead that is told the teacher's gain (distillation's case)
    torch.testing.assert_close(lead.to_absolute(a) * lead.scale, lead.targets(a), rtol=0, atol=1e-12)
    torch.testing.assert_close(plain.to_absolute(a, "reference_residual", 1.0), lead.to_absolute(a), rtol=0, atol=1e-12)


def test_env_state_lives_on_the_backend_device():
    env = _env()
    for name in ("clip", "t0", "steps", "err_sum", "durations", "allowed", "scale"):
        assert getattr(env, name).device == env.device, name
    assert env._n_done.device == env.device


def test_clip_ids_are_checked_once_at_construction():
    from lma_core.errors import LmaError
    from lma_core.train.tracker import make_env

    lib = SyntheticLibrary(("wave",), 1.0)
    with pytest.raises(LmaError, match="clip ids"):
        make_env(from_dict(TrackingEnvConfig, CFG), 2, lib, seed=0, clip_ids=torch.tensor([0, 1]))


def test_library_sample_without_the_id_check_is_the_same(tmp_path):
    from lma_core.errors import LmaError
    from lma_core.motion.library import MotionLibrary

    lib = MotionLibrary.load(write_library_npz(tmp_path / "lib.npz"))
    ids, t = torch.tensor([0, 1, 1]), torch.tensor([0.0, 0.51, 1.7], dtype=torch.float64)
    a, b = lib.sample(ids, t), lib.sample(ids, t, check_ids=False)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(LmaError, match="clip ids"):
        lib.sample(torch.tensor([2]), torch.tensor([0.0]))
    # the env on a real library skips the per-call check (it validated its ids once)
    env = _env(library=lib)
    assert env._check_ids is False and torch.isfinite(env.reset()).all()


@pytest.mark.slow
def test_env_on_warp_cpu_follows_mujoco():
    pytest.importorskip("mujoco_warp")
    ref, warp = _env(), _env("warp", "cpu")
    assert type(warp.backend).__name__ == "WarpBackend" and warp.device == torch.device("cpu")
    a, b = _roll(ref), _roll(warp)
    assert sorted(a) == sorted(b)
    for k in a:
        if k.startswith("done"):
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        elif k.startswith(("obs", "final")):
            np.testing.assert_allclose(b[k], a[k], rtol=0, atol=5e-4, err_msg=k)
        elif k.startswith("rew"):
            np.testing.assert_allclose(b[k], a[k], rtol=0, atol=1e-5, err_msg=k)
    np.testing.assert_allclose(b["counters"], a["counters"], rtol=1e-4)


if __name__ == "__main__":
    torch.set_num_threads(1)
    np.savez_compressed(GOLDEN, **_roll(_env()))
    print(f"wrote {GOLDEN}")
