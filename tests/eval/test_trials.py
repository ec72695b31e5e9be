"""Player specs and pairings; real rally trials of the scripted pairing in batched worlds."""

from __future__ import annotations

import numpy as np
import pytest

from lma_core.errors import ConfigError
from lma_core.eval.trials import PlayerSpec, pairing_label, parse_pairing, play


def test_specs_and_pairings_parse():
    assert PlayerSpec.parse("scripted") == PlayerSpec("scripted", None)
    s = PlayerSpec.parse("task_policy:runs/a/ckpt/step_1.json")
    assert s.checkpoint == "runs/a/ckpt/step_1.json" and s.label == "task_policy[a/step_1]"  # the run names a step
    assert PlayerSpec.parse("lma:sweep/vii_s0/final.json").label == "lma[vii_s0/final]"
    assert PlayerSpec.parse("task_policy:presets/weights/tp.json").label == "task_policy[tp]"
    a, b = parse_pairing("scripted")
    assert a == b and pairing_label((a, b)) == "scripted"
    a, b = parse_pairing("task_policy:x.json+scripted")
    assert (a.method, b.method) == ("task_policy", "scripted")
    assert pairing_label((a, b)) == "task_policy[x] vs scripted"
    with pytest.raises(ConfigError, match="expected"):
        parse_pairing("a+b+c")


def test_scripted_rally_trials_in_batched_worlds():
    tr = play(parse_pairing("scripted"), sport="table_tennis", mode="rally", episodes=2, worlds=2, max_steps=2000)
    assert len(tr.rally_hits) == 2 and tr.unstable == 0
    # scripted rackets keep the ball in play: each trial reaches the 20 s episode limit with many strokes
    assert tr.truncated.all() and (tr.rally_hits >= 10).all()
    assert np.all(tr.winner == -1)  # a time-limited point has no winner
    assert tr.ending.tolist() == ["none", "none"]  # no fault ended them


def test_trials_say_how_each_point_ended():
    """The shipped latent policies rally about one stroke per point: each of 6 points ends in a fault, named."""
    from lma_core.eval.trials import PlayerSpec
    from lma_core.sim.events import REASONS

    tp = PlayerSpec("task_policy", "presets/weights/task_latent_table_tennis_cpu.json")
    tr = play((tp, tp), sport="table_tennis", mode="rally", episodes=6, worlds=6, max_steps=900)
    assert len(tr.ending) == len(tr.rally_hits) == 6
    assert set(tr.ending.tolist()) <= set(REASONS) - {"none"}


def test_record_pairs_each_landing_with_its_target_and_the_opponent():
    from lma_core.eval.record import OPPONENT_FIELDS, record

    rec = record(parse_pairing("scripted"), sport="table_tennis", steps=90, worlds=4)
    assert rec.obs["s_g"].shape == (90 * 4, 15) and rec.z is None  # scripted rackets have no latent
    assert len(rec.landing) == len(rec.target) == len(rec.opponent) >= 4
    # the scripted racket aims at p_ball*: each shot lands near the target it was hit at (tens of cm),
    # nearer than to the other shots' targets (a misaligned bookkeeping would not be)
    own = np.linalg.norm(rec.landing - rec.target, axis=1)
    other = np.linalg.norm(rec.landing - np.roll(rec.target, 1, axis=0), axis=1)
    assert np.median(own) < 0.3 and own.mean() < other.mean()
    assert (rec.landing[:, 0] > 0).all()  # on seat 1's half
    assert (rec.opponent[:, OPPONENT_FIELDS.index("racket_x")] > 0).all()  # the opponent's racket across the net


def test_record_latents_of_a_task_policy(tmp_path):
    from lma_core.eval.record import record
    from tests.rally.task_ckpt import make_task_checkpoint

    ck = make_task_checkpoint(tmp_path / "tp", prior="tiny", actor_hidden=(16,))
    rec = record(parse_pairing(f"task_policy:{ck}"), sport="table_tennis", steps=6, worlds=2, trajectory_steps=4)
    assert rec.z.shape == (12, 8) and np.array_equal(rec.z, rec.z_adj)  # the baseline adjusts nothing
    assert rec.trajectory["z"].shape == (4, 8)


class _ScriptedEnv:
    """A one-world stand-in for SportVecEnv replaying a fixed list of events (what record reads)."""

    def __init__(self, script):
        import torch

        self.script, self.t, self.torch = script, 0, torch
        self.history = type("H", (), {"buf": torch.zeros(1, 2, 1, 6)})()
        self.history.buf[0, 0, 0, 3] = 2.5  # seat 0's opponent racket x
        self.ball_target = torch.tensor([[[0.9, 0.1, 0.0], [0.0, 0.0, 0.0]]])

    def reset(self, seed=None):
        return {k: self.torch.zeros(1, 2, d) for k, d in (("s_t", 0), ("s_g", 15), ("s_mi", 6))}

    def step(self, actions):
        torch = self.torch
        e = self.script[self.t] if self.t < len(self.script) else {}
        self.t += 1
        ev = type("E", (), {})()
        ev.stroke = torch.tensor([e.get("stroke", [False, False])])
        ev.hit = ev.stroke.clone()
        ev.landed = torch.tensor([e.get("landed", [False, False])])
        ev.land_pos = torch.tensor([e.get("pos", [0.0, 0.0, 0.0])])
        info = {"events": ev, "done": torch.tensor([e.get("done", False)])}
        return self.reset(), None, None, None, info

    def close(self):
        pass


def test_record_finds_second_bounces_before_the_opponent_touches(monkeypatch):
    import torch

    import lma_core.eval.record as rec_mod

    script = [{"stroke": [True, False]}, {"landed": [False, True], "pos": [1.0, 0.2, 0.76]},
              {"landed": [False, True], "pos": [1.3, 0.3, 0.76], "done": True},  # bounced again: point over
              {"stroke": [True, False]}, {"landed": [False, True], "pos": [0.5, -0.1, 0.76]},
              {"stroke": [False, True]}, {"landed": [True, False], "pos": [-0.8, 0.0, 0.76]}]  # returned: no second
    monkeypatch.setattr(rec_mod, "make_env", lambda *a, **k: _ScriptedEnv(script))

    class Still:
        name, body = "still", "kinematic"

        def bind(self, env, seat):
            pass

        def act(self, obs):
            return torch.zeros(1, 13)

    r = rec_mod.record(parse_pairing("scripted"), sport="table_tennis", steps=len(script), worlds=1,
                       players=[Still(), Still()])
    assert r.landing.tolist() == [[1.0, pytest.approx(0.2)], [0.5, pytest.approx(-0.1)]]
    assert r.landing2[0].tolist() == [pytest.approx(1.3), pytest.approx(0.3)]
    assert np.isnan(r.landing2[1]).all()
    assert r.target.tolist() == [[pytest.approx(0.9), pytest.approx(0.1)]] * 2
    assert r.opponent[:, 3].tolist() == [2.5, 2.5]


def test_sobol_target_of_a_task_policy_is_its_latent(tmp_path):
    from lma_core.eval.analyses_model import sobol_target
    from tests.rally.task_ckpt import make_task_checkpoint

    ck = make_task_checkpoint(tmp_path / "tp", prior="tiny", actor_hidden=(16,))
    assert sobol_target(f"task_policy:{ck}", "table_tennis") == ("latent", ["s_t", "s_g"])
    with pytest.raises(ConfigError, match="no latent network"):
        sobol_target("scripted", "table_tennis")


@pytest.mark.parametrize("method, expected", [("lma_frozen", ("policy.adjuster", ["s_mi", "z"])),
                                              ("widened", ("latent", ["s_t", "s_g", "s_mi"])),
                                              ("finetune", ("latent", ["s_t", "s_g"]))])
def test_sobol_target_of_interaction_methods(method, expected, tmp_path):
    # Fig. 6 looks at the adjuster, Fig. 20 at method iii's pi_h, which reads s_mi too
    from lma_core.eval.analyses_model import sobol_target
    from lma_core.train.interact import InteractTrainer
    from tests.train.interact_fixtures import tiny_config, tiny_task_policy

    tr = InteractTrainer(tiny_config(tiny_task_policy(tmp_path), method), tmp_path / "run")
    try:
        snap = tr.snapshot()
    finally:
        tr.close()
    assert sobol_target(f"lma:{snap.with_suffix('.json')}", "table_tennis") == expected
