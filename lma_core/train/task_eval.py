"""Metrics of the task stage: hit rate, successful-return rate, landing error to p_ball*, fall rate
and cumulative reward J, over training rollouts and in evaluations (random targets, as trained,
and fixed targets such as the four corners of the opponent's half), plus their plots.

A *ball* is one launch of the ball machine toward the agent. It counts once it is resolved:
the episode ends by a fault or a fall (not returned unless it already landed in), or the machine
relaunches after the agent's shot. A relaunch without a hit means the machine's own launch failed
(net, out): that ball is no test of the agent and is left out. So are balls cut by the time limit
before the agent touched them and anything in a world whose physics went unstable.

- hit rate: balls the racket touched / balls; return rate: balls that landed legally in the
  opponent's half / balls (SMPLOlympics' success).
- landing error: horizontal distance of the landing to p_ball* over returned balls
  (``landing_error_any``: first landing after the hit, wherever it was).
- fall rate: episodes that ended with a fall / episodes. J: mean sum of r_g per episode
  (``J_total``: of the reward the learner got, r_g or the AMP mix).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import torch
from torch import Tensor

from lma_core.atomic import atomic_path
from lma_core.sim.events import REASON

Policy = Callable[[Tensor, Tensor], Tensor]
"""(s_t [N, 358], s_g [N, 15]) -> action [N, 69]."""


class TaskStats:
    """Running counts of resolved balls and ended episodes of player 0 in N task-mode worlds.

    Everything (per-world progress and the totals) is a tensor on ``device``, the env's, so a
    training step reads nothing back to the host; ``summary`` does once per rollout.
    """

    _TOTALS = ("balls", "hits", "returns", "landed_any", "episodes", "falls", "steps", "len_sum",
               "err_ret_sum", "err_any_sum", "j_task", "j_total")

    def __init__(self, num_worlds: int, keep_landings: bool = False, device: str | torch.device = "cpu"):
        self.n = int(num_worlds)
        self.device = dev = torch.device(device)
        self.keep_landings = keep_landings
        self.landings: list[Tensor] = []
        z = lambda dt=torch.bool: torch.zeros(self.n, dtype=dt, device=dev)  # noqa: E731
        self.hit, self.returned, self.landed = z(), z(), z()
        self.err_ret, self.err_any = z(torch.float64), z(torch.float64)
        self.land_xy = torch.zeros(self.n, 2, dtype=torch.float64, device=dev)
        self.ep_task, self.ep_total, self.ep_len = z(torch.float64), z(torch.float64), z(torch.long)
        self.clear()

    def clear(self) -> None:
        """Zero the totals (per-world progress of live balls and episodes is kept)."""
        self._tot = {k: torch.zeros((), dtype=torch.float64, device=self.device) for k in self._TOTALS}
        self.landings = []
        self.errors: list[Tensor] = []

    balls = property(lambda self: int(self._tot["balls"]), doc="Balls resolved since ``clear``.")
    hits = property(lambda self: int(self._tot["hits"]), doc="Of those, balls the racket touched.")
    returns = property(lambda self: int(self._tot["returns"]), doc="Of those, balls returned legally.")
    episodes = property(lambda self: int(self._tot["episodes"]), doc="Episodes ended (stable worlds).")
    falls = property(lambda self: int(self._tot["falls"]), doc="Of those, episodes ended by a fall.")
    steps = property(lambda self: int(self._tot["steps"]), doc="World-steps folded in since ``clear``.")

    def update(self, info: dict, reward: Tensor, target: Tensor, terminated: Tensor, truncated: Tensor) -> None:
        """Fold one env step in. ``reward [N]`` what the learner got, ``target [N, 3]`` p_ball* before the step."""
        dev, f8 = self.device, torch.float64
        ev = info["events"]
        unstable = info["unstable"].to(dev).bool()
        relaunch = info["relaunch"].to(dev).bool()
        term, trunc = terminated.to(dev).bool(), truncated.to(dev).bool()
        self.hit |= ev.hit[:, 0].to(dev).bool()
        land_pos = ev.land_pos[:, :2].to(dev, f8)
        err = (land_pos - target[:, :2].to(dev, f8)).norm(dim=-1)
        first_land = ev.landed.any(-1).to(dev).bool() & self.hit & ~self.landed
        self.err_any = torch.where(first_land, err, self.err_any)
        self.land_xy = torch.where(first_land.unsqueeze(-1), land_pos, self.land_xy)
        self.landed |= first_land
        new_ret = ev.returned[:, 0].to(dev).bool() & ~self.returned
        self.err_ret = torch.where(new_ret, err, self.err_ret)
        self.returned |= new_ret
        r_task = info["reward_terms"]["task"][:, 0].to(dev, f8)
        self.ep_task += r_task
        self.ep_total += reward.to(dev, f8)
        self.ep_len += 1
        t = self._tot
        t["steps"] += self.n

        stable = ~unstable
        counted = (term & stable) | (relaunch & self.hit) | (trunc & stable & self.hit)
        ret = counted & self.returned
        land = counted & self.landed
        done = term | trunc
        ended = done & stable
        for k, v in (("balls", counted), ("hits", counted & self.hit), ("returns", ret), ("landed_any", land),
                     ("episodes", ended), ("falls", ended & (info["reason"].to(dev) == REASON["fall"]))):
            t[k] += v.sum()
        t["err_ret_sum"] += torch.where(ret, self.err_ret, 0.0).sum()
        t["err_any_sum"] += torch.where(land, self.err_any, 0.0).sum()
        t["j_task"] += torch.where(ended, self.ep_task, 0.0).sum()
        t["j_total"] += torch.where(ended, self.ep_total, 0.0).sum()
        t["len_sum"] += torch.where(ended, self.ep_len, 0).sum()
        if self.keep_landings and bool(ret.any()):
            self.landings.append(self.land_xy[ret].clone())
            self.errors.append(self.err_ret[ret].clone())

        new_ball = done | relaunch
        for name in ("hit", "returned", "landed"):
            setattr(self, name, getattr(self, name) & ~new_ball)
        for name in ("ep_task", "ep_total"):
            setattr(self, name, torch.where(done, 0.0, getattr(self, name)))
        self.ep_len = torch.where(done, 0, self.ep_len)

    def summary(self, dt: float) -> dict[str, float]:
        """Rates and means of what was counted since ``clear`` (absent where nothing was counted)."""
        v = {k: float(x) for k, x in zip(self._TOTALS, torch.stack(list(self._tot.values())).tolist())}
        out: dict[str, float] = {}
        if v["balls"]:
            out.update(balls=v["balls"], hit_rate=v["hits"] / v["balls"], return_rate=v["returns"] / v["balls"])
        if v["returns"]:
            out["landing_error"] = v["err_ret_sum"] / v["returns"]
            if self.errors:  # kept with keep_landings: the median, what the task aims are stated in
                out["landing_error_median"] = float(torch.cat(self.errors).median())
        if v["landed_any"]:
            out["landing_error_any"] = v["err_any_sum"] / v["landed_any"]
        if v["episodes"]:
            e = v["episodes"]
            out.update(episodes=e, fall_rate=v["falls"] / e, J=v["j_task"] / e, J_total=v["j_total"] / e,
                       episode_length_s=v["len_sum"] * dt / e, balls_per_episode=v["balls"] / e)
        return out

    def landing_points(self) -> Tensor:
        """Landing (x, y) of every returned ball seen (needs ``keep_landings``), on the CPU."""
        return torch.cat(self.landings).cpu() if self.landings else torch.zeros(0, 2, dtype=torch.float64)


def corner_targets(target_x: tuple[float, float], target_y: tuple[float, float]) -> dict[str, tuple[float, float]]:
    """The four corners of the p_ball* sampling box in the opponent's half (player 0's view, x > 0)."""
    (x0, x1), (y0, y1) = target_x, target_y
    return {"short_right": (x0, y0), "short_left": (x0, y1), "deep_right": (x1, y0), "deep_left": (x1, y1)}


@torch.no_grad()
def run_episodes(env, policy: Policy, episodes: int, max_steps: int, seed: int = 0,
                 target_xy: tuple[float, float] | None = None, keep_landings: bool = False) -> TaskStats:
    """Play task-mode episodes with a deterministic policy until ``episodes`` ended or ``max_steps``.

    ``target_xy`` fixes p_ball* for every ball (through the env's target queue, refilled as it
    drains); otherwise targets are random as in training.
    """
    obs = env.reset(seed=seed)
    n, dev = env.num_worlds, env.device
    ids = torch.arange(n, device=dev)
    stats = TaskStats(n, keep_landings=keep_landings, device=dev)
    if target_xy is not None:
        xy = torch.tensor(target_xy, dtype=torch.float32, device=dev)
        env.set_ball_target(ids, 0, xy)
        _top_up(env, xy)
    for _ in range(max_steps):
        target = env.ball_target[:, 0].clone()
        a = policy(obs["s_t"][:, 0], obs["s_g"][:, 0])
        obs, r, term, trunc, info = env.step(a.unsqueeze(1))
        stats.update(info, r[:, 0], target, term, trunc)
        if target_xy is not None:
            _top_up(env, xy)
        if stats.episodes >= episodes:
            break
    return stats


def _top_up(env, xy: Tensor, low: int = 2, fill: int = 8) -> None:
    need = (env.queue_len[:, 0] < low).nonzero().squeeze(-1)
    if need.numel():
        env.queue_ball_targets(need, 0, xy.view(1, 1, 2).expand(need.numel(), fill, 2))


def evaluate(env, policy: Policy, episodes: int, max_steps: int, seed: int = 0,
             targets: dict[str, tuple[float, float]] | None = None) -> dict[str, float]:
    """``eval/...`` metrics with random targets, and per fixed target when ``targets`` are given."""
    out = {f"eval/{k}": v for k, v in run_episodes(env, policy, episodes, max_steps, seed).summary(env.dt).items()}
    out["eval/score"] = out.get("eval/return_rate", 0.0) + 0.1 * out.get("eval/hit_rate", 0.0)
    for name, xy in (targets or {}).items():
        res = run_episodes(env, policy, episodes, max_steps, seed, target_xy=xy).summary(env.dt)
        for k in ("return_rate", "landing_error", "hit_rate"):
            if k in res:
                out[f"eval/target_{name}_{k}"] = res[k]
    return out


def plot_landings(court, targets: dict[str, tuple[float, float]], landings: dict[str, Tensor], path: str | Path,
                  title: str = "") -> Path:
    """Opponent's half seen from above: each fixed target (cross) and where the returns landed (dots)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    L, W = court.half_length, court.half_width
    fig, ax = plt.subplots(figsize=(6.0, min(8.0, max(3.0, 6.0 * 2 * W / L))))
    ax.plot([0, L, L, 0, 0], [-W, -W, W, W, -W], color="k", lw=1)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (name, xy) in enumerate(targets.items()):
        c = colors[i % len(colors)]
        pts = landings.get(name)
        if pts is not None and len(pts):
            ax.scatter(pts[:, 0], pts[:, 1], s=8, color=c, alpha=0.6)
        ax.scatter([xy[0]], [xy[1]], marker="x", s=80, color=c, label=name)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, from the net)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(title or "landings per fixed target", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_path(path) as tmp:  # a failed write keeps the previous PNG
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return path


def nan_to_none(d: dict[str, float]) -> dict[str, float | None]:
    """JSON-friendly copy (NaN -> None)."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


def evaluate_checkpoint(path: str | Path, episodes: int = 64, envs: int = 16, max_s: float = 120.0, seed: int = 0,
                        fixed_targets: bool = True, out_dir: str | Path | None = None, threads: int = 2,
                        backend: str = "mujoco", device: str = "cpu", sport_overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """Evaluate a task-policy checkpoint in the sport world it was trained in; writes eval.json and PNGs.

    The sport env runs on ``backend`` (mujoco | warp) with its tensors and the policy on ``device``.
    ``sport_overrides`` (``a.b=value``) change that world, e.g. ``launch.return_share=0`` to face
    the ball machine alone after training on a mix.

    Random targets as in training, then (``fixed_targets``) p_ball* fixed at each corner of the
    target box; a PNG of where the returns landed per target, and the run's learning curves when
    the checkpoint sits in (or under) a run folder with ``metrics.csv``.
    """
    import json

    from lma_core.config.loader import from_dict
    from lma_core.sim.ball import court_from_preset
    from lma_core.sim.sport import SportPreset
    from lma_core.sim.vec_env import SportVecEnv
    from lma_core.train.logging import plot_curves
    from lma_core.train.task import CURVE_KEYS, PROGRESS_KEYS, load_task_policy

    from lma_core.train.placement import check_placement

    device = check_placement(backend, device)
    policy, meta = load_task_policy(path)
    policy.to(device)
    from lma_core.config.loader import apply_overrides

    sport_doc = apply_overrides(dict(meta["sport_preset"]), list(sport_overrides), source="--sport-set")
    preset = from_dict(SportPreset, sport_doc, source=f"{path} (sport_preset)")
    tier = "latent" if meta.get("arch", {}).get("prior_arch", {}).get("tier") == "latent" else "physics"
    if tier == "latent":  # the kinematic world the policy trained in, on its ball engine
        from lma_core.train.latent_world import make_latent_backend

        ball = meta.get("config", {}).get("env", {}).get("ball_model", "batched")
        backend = make_latent_backend(preset, envs, 1, ball=ball, threads=threads)
    env = SportVecEnv(preset, envs, 1, mode="task", backend=backend, seed=seed, device=device, num_threads=threads)
    max_steps = max(1, round(max_s / env.dt))
    ckpt = Path(path)
    out = Path(out_dir) if out_dir is not None else ckpt.parent / "eval"
    out.mkdir(parents=True, exist_ok=True)
    try:
        res = run_episodes(env, policy, episodes, max_steps, seed, keep_landings=True).summary(env.dt)
        doc: dict = {"checkpoint": str(ckpt), "sport": preset.sport, "tier": tier, "sport_overrides": list(sport_overrides),
                     "backend": backend if isinstance(backend, str) else type(backend).__name__, "device": device,
                     "env_steps": meta.get("env_steps"),
                     "prior_random_weights": meta.get("prior", {}).get("random_weights"), "episodes_asked": episodes,
                     "worlds": envs, "random_targets": res, "fixed_targets": {}}
        if fixed_targets:
            targets = corner_targets(preset.episode.target_x, preset.episode.target_y)
            landings = {}
            for name, xy in targets.items():
                st = run_episodes(env, policy, episodes, max_steps, seed, target_xy=xy, keep_landings=True)
                doc["fixed_targets"][name] = {"target_xy": list(xy), **st.summary(env.dt)}
                landings[name] = st.landing_points()
            doc["landings_png"] = str(plot_landings(court_from_preset(preset), targets, landings, out / "landings.png",
                                                    f"{preset.sport}: returns per fixed target"))
    finally:
        env.close()
    for run_dir in (ckpt.parent, ckpt.parent.parent):
        if (run_dir / "metrics.csv").is_file():
            png = plot_curves(run_dir / "metrics.csv", out / "curves.png", list(dict.fromkeys((*PROGRESS_KEYS, *CURVE_KEYS))))
            doc["curves_png"] = str(png) if png else None
            break
    (out / "eval.json").write_text(json.dumps(doc, indent=2, default=float) + "\n", encoding="utf-8")
    return doc
