"""A fast trainer for runner tests: PPO on a stateless toy env (no physics). Run as a script
it trains into a folder, so a test can SIGKILL it mid-run and resume it."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import torch

from lma_core.models.policy import Critic, GaussianActor
from lma_core.train import checkpoint as ck
from lma_core.train import runner
from lma_core.train.config import PPOConfig, RunConfig
from lma_core.train.ppo import PPO


class ToyEnv:
    """Reward -||a - 0.5||^2; observations are zeros."""

    num_envs, obs_dim, act_dim = 16, 2, 3

    def reset(self):
        return torch.zeros(self.num_envs, self.obs_dim)

    def step(self, a):
        z = torch.zeros(self.num_envs, dtype=torch.bool)
        return torch.zeros(self.num_envs, self.obs_dim), -(a - 0.5).square().sum(-1), z, z, {}


class ToyTrainer:
    kind = "toy"

    def __init__(self, delay: float = 0.0):
        torch.manual_seed(0)
        self.env, self.delay = ToyEnv(), delay
        self.ppo = PPO(PPOConfig(horizon=4, epochs=1, minibatch_size=64, lr=1e-3), GaussianActor(2, 3, (8,)),
                       Critic(2, (8,)), 2, 3)
        self.obs = self.env.reset()

    env_steps = property(lambda self: self.ppo.env_steps)
    updates = property(lambda self: self.ppo.updates)

    def iteration(self):
        time.sleep(self.delay)
        ro, self.obs, st = self.ppo.collect(self.env, self.obs)
        st.update(self.ppo.update(ro))
        return st

    def evaluate(self):
        return {"eval/score": -float((self.ppo.act(torch.zeros(1, 2), True) - 0.5).square().sum())}

    def state_tensors(self):
        return {**self.ppo.state_tensors(), **ck.optimizer_tensors(self.ppo.optimizer)}

    def load_state_tensors(self, tensors, meta):
        self.ppo.load_state_tensors({k: v for k, v in tensors.items() if not k.startswith(("optim.", "rng."))})
        ck.load_optimizer_tensors(self.ppo.optimizer, tensors)
        self.ppo.env_steps, self.ppo.updates = meta["env_steps"], meta["updates"]

    def meta(self):
        return {"arch": {"hidden": [8]}}

    def weights(self):
        return self.ppo.state_tensors()


def main(out: str, total: int, delay: float, resume: bool) -> None:
    cfg = RunConfig(total_env_steps=total, checkpoint_every_s=0.3, eval_every=5)
    runner.run(ToyTrainer(delay), cfg, Path(out), resume=resume, best_key="eval/score")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4] == "resume")
