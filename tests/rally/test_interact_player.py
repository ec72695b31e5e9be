"""The ``lma`` player: interaction-stage checkpoints in rallies (each seat its own learner), the
adjust hook equal to the trained policy's deterministic action, errors, a short rally with USD export."""

from __future__ import annotations

import pytest
import torch
from pxr import Usd

from lma_core.errors import InputFileError
from lma_core.rally.generate import generate_rally
from lma_core.rally.interact_player import InteractPlayer
from lma_core.rally.players import load_player, method_for_checkpoint
from lma_core.sim.sport import load_sport
from lma_core.train.interact import InteractTrainer
from tests.export.test_usd import validation_errors
from tests.train.interact_fixtures import tiny_config, tiny_task_policy

TT = load_sport("table_tennis")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two updates of lma_joint (eta 1, so the adjuster shows) and of prior_strategy, saved as checkpoints."""
    d = tmp_path_factory.mktemp("lma_player")
    tp = tiny_task_policy(d)
    out = {}
    for method in ("lma_joint", "prior_strategy", "residual"):
        tr = InteractTrainer(tiny_config(tp, method, "eta=1.0", "swap_every=1"), d / method)
        try:
            tr.iteration()
            tr.iteration()
            with torch.no_grad():
                for p in tr.policies:
                    for m in ("adjuster", "strategy", "residual"):
                        if hasattr(p, m):
                            getattr(p, m).net.out.weight.normal_(0, 0.5)  # make the added module matter
            out[method] = (tr.snapshot(), [p for p in tr.policies])
        finally:
            tr.close()
    return out


def _obs(n: int, mi: int = 6) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(2)
    o = {"s_t": torch.randn(n, 358, generator=g), "s_g": torch.randn(n, 15, generator=g), "s_mi": torch.randn(n, mi, generator=g)}
    o["s_t"][:, 0] = o["s_t"][:, 0].abs() + 0.5
    return o


@pytest.mark.parametrize("method", ["lma_joint", "residual"])
def test_each_seat_plays_its_learner_exactly(runs, method):
    ckpt, pols = runs[method]
    assert method_for_checkpoint(ckpt) == "lma"
    obs = _obs(3)
    acts = []
    for seat in (0, 1):
        p = load_player("lma", preset=TT, seat=seat, checkpoint=ckpt)
        assert isinstance(p, InteractPlayer) and p.info["method_trained"] == method
        flat = torch.cat([obs["s_t"], obs["s_g"], obs["s_mi"]], -1)
        want, _ = pols[seat].act(flat)
        got = p.act(obs)
        assert torch.equal(got, want)
        acts.append(got)
    assert not torch.equal(acts[0], acts[1])  # the two learners differ


def test_adjust_hook_is_z_plus_eta_dz(runs):
    ckpt, pols = runs["lma_joint"]
    p = load_player("lma", preset=TT, seat=0, checkpoint=ckpt)
    obs = _obs(2)
    with torch.inference_mode():
        z = p.latent(obs["s_t"], obs["s_g"], obs["s_mi"])
        dz = p.policy.adjuster(obs["s_mi"], z)
        assert torch.equal(p.adjust(z, obs), z + 1.0 * dz) and dz.abs().max() > 1e-3


def test_loader_errors_name_the_file(runs, tmp_path):
    ckpt, _ = runs["lma_joint"]
    with pytest.raises(InputFileError, match=r"trained for 'table_tennis', this rally is 'tennis'"):
        load_player("lma", preset=load_sport("tennis"), seat=0, checkpoint=ckpt)
    task = tiny_task_policy(tmp_path)
    with pytest.raises(InputFileError, match=r"checkpoint holds a 'task_policy', the lma player needs an 'interact_policy'"):
        load_player("lma", preset=TT, seat=0, checkpoint=task)


def test_short_rallies_play_and_export_usd(runs, tmp_path):
    for method in ("lma_joint", "prior_strategy"):
        ckpt, _ = runs[method]
        r = generate_rally("table_tennis", seconds=1.0, seed=3, checkpoints=[ckpt])
        assert r.meta["players"][0]["method"] == r.meta["players"][1]["method"] == "lma"
        assert r.num_frames == 31 and r.meta["players"][1]["seat_learner"] == 1
        again = generate_rally("table_tennis", seconds=1.0, seed=3, checkpoints=[ckpt], overrides=["fast=false"])
        for name, arr in r.arrays().items():
            assert (arr == again.arrays()[name]).all(), name
    stage = Usd.Stage.Open(str(r.to_usd(tmp_path / "lma.usd", fps=24)))
    assert validation_errors(stage) == []


def test_a_history_of_four_is_given_to_the_player(tmp_path):
    """generate_rally builds its env with the players' opponent history (A.8)."""
    tr = InteractTrainer(tiny_config(tiny_task_policy(tmp_path), "lma_frozen", "env.opp_history=4"), tmp_path / "h4")
    try:
        ckpt = tr.snapshot()
    finally:
        tr.close()
    p = load_player("lma", preset=TT, seat=0, checkpoint=ckpt)
    assert p.opp_history == 4 and p.policy.mi_dim == 24
    r = generate_rally("table_tennis", seconds=0.5, seed=1, checkpoints=[ckpt])
    assert r.num_frames == 16


def test_strategy_sets_one_target_per_world_in_batched_worlds(runs):
    """Methods ix-xi in the evaluation's batched worlds: each world gets the p_ball* its own
    observation asks for (the one-world rally API set world 0's only, and failed on a SportVecEnv)."""
    from lma_core.eval.trials import PlayerEnvView, make_env, play
    from lma_core.models.strategy import target_xy

    ckpt, _ = runs["prior_strategy"]
    pls = [load_player("lma", preset=TT, seat=s, checkpoint=ckpt) for s in (0, 1)]
    env = make_env(TT, pls, 3, "rally", 0, 1)
    try:
        obs = env.reset(seed=0)
        for s, p in enumerate(pls):
            p.bind(PlayerEnvView(env), s)
        for seat in (0, 1):
            o = {k: v[:, seat] for k, v in obs.items()}
            pls[seat].act(o)
            flat = torch.cat([o["s_t"], o["s_g"], o["s_mi"][..., :pls[seat].policy.mi_dim]], -1)
            with torch.inference_mode():
                want = target_xy(pls[seat].policy.strategy(flat), tuple(env.ep.target_x), tuple(env.ep.target_y), seat)
            torch.testing.assert_close(env.ball_target[:, seat, :2], want)
            assert not torch.allclose(want[0], want[1])  # per world, not world 0's everywhere
    finally:
        env.close()
    trials = play(None, sport="table_tennis", mode="rally", episodes=2, worlds=2, max_steps=15, players=pls)
    assert trials.steps == 15
    one = play(None, sport="table_tennis", mode="rally", episodes=1, worlds=1, max_steps=5, players=pls)
    assert one.steps == 5  # a batched env of one world takes the same path
