"""Trained players in rallies (the ``task_policy`` method): loading and its errors, the plain-call
fast path against the module path and ``TaskPolicy`` itself, determinism, fast rally == batched
reference rally, seat 1's mirrored view, shot plans reaching s_g, defaults from presets/rally.toml,
USD export of a simulated-humanoid rally, and the command line."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import torch
from pxr import Usd
from typer.testing import CliRunner

from lma_core.cli.main import app
from lma_core.config.loader import PRESETS_DIR
from lma_core.errors import ConfigError, InputFileError
from lma_core.rally.generate import generate_rally
from lma_core.rally.players import load_player, method_for_checkpoint
from lma_core.rally.rally_env import RallyEnv, _WORLD0
from lma_core.rally.trained import LatentPlayer, load_task_policy_player
from lma_core.sim.sport import load_sport
from tests.export.test_usd import validation_errors
from tests.rally.task_ckpt import SHIPPED_PRIOR, make_task_checkpoint

TT = load_sport("table_tennis")


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory):
    """Two different random-weight table-tennis task policies over the shipped prior, a tennis
    one, and one over a tiny prior (pi_h's output gain 0.5 so that pi_h matters)."""
    d = tmp_path_factory.mktemp("task_ckpts")
    return {"a": make_task_checkpoint(d / "a", out_gain=0.5, seed=0),
            "b": make_task_checkpoint(d / "b", out_gain=0.5, seed=1),
            "tennis": make_task_checkpoint(d / "tennis", "tennis", out_gain=0.5),
            "tiny": make_task_checkpoint(d / "tiny", prior="tiny", actor_hidden=(32,), out_gain=0.5)}


@pytest.fixture(scope="module")
def pair(ckpts):
    """A 3-second rally of two different task policies."""
    return generate_rally("table_tennis", seconds=3.0, seed=5, method="task_policy", checkpoints=[ckpts["a"], ckpts["b"]])


def _obs(n: int, gen: torch.Generator) -> dict[str, torch.Tensor]:
    return {"s_t": torch.randn(n, 358, generator=gen), "s_g": torch.randn(n, 15, generator=gen),
            "s_mi": torch.randn(n, 6, generator=gen)}


# --- loading -----------------------------------------------------------------------------------

def test_loader_builds_the_checkpoints_task_policy(ckpts):
    from lma_core.train.task import load_task_policy

    p = load_player("task_policy", preset=TT, seat=1, checkpoint=ckpts["a"])
    assert isinstance(p, LatentPlayer) and p.seat == 1 and p.body == "simulated" and p.kind == "trained"
    ref, meta = load_task_policy(ckpts["a"])  # the training stage's own loader
    for (k, v), (k2, v2) in zip(p.policy.state_dict().items(), ref.state_dict().items()):
        assert k == k2 and torch.equal(v, v2), k
    assert p.info["tensors_sha256"] == meta["tensors_sha256"] and p.checkpoint_path == ckpts["a"]
    assert p.share_key != load_player("task_policy", preset=TT, seat=0, checkpoint=ckpts["b"]).share_key
    assert method_for_checkpoint(ckpts["a"]) == "task_policy"
    # the .safetensors half names the same checkpoint
    q = load_task_policy_player(ckpts["a"].with_suffix(".safetensors"), preset=TT, seat=0)
    assert q.share_key == p.share_key


def test_loader_errors_name_the_file(ckpts, tmp_path):
    with pytest.raises(InputFileError, match=r"prior_cpu\.json: checkpoint holds a 'prior', the task_policy player needs a 'task_policy'"):
        load_player("task_policy", preset=TT, seat=0, checkpoint=SHIPPED_PRIOR)
    with pytest.raises(InputFileError, match=r"tennis\.json: task policy was trained for 'tennis', this rally is 'table_tennis'"):
        load_player("task_policy", preset=TT, seat=0, checkpoint=ckpts["tennis"])
    slow = make_task_checkpoint(tmp_path / "slow", prior="tiny", actor_hidden=(8,), control_dt=1 / 60)
    with pytest.raises(InputFileError, match=r"slow\.json: task policy acts at 60 Hz, the sport preset at 30 Hz"):
        load_player("task_policy", preset=TT, seat=0, checkpoint=slow)
    no_prior = make_task_checkpoint(tmp_path / "no_prior", prior="tiny", actor_hidden=(8,), drop=("prior.",))
    with pytest.raises(InputFileError, match=r"no_prior\.json: checkpoint holds no frozen motion prior \(prior\.\* tensors\)"):
        load_player("task_policy", preset=TT, seat=0, checkpoint=no_prior)
    half = make_task_checkpoint(tmp_path / "half", prior="tiny", actor_hidden=(8,), drop=("prior.decoder.",))
    with pytest.raises(InputFileError, match=r"half\.json: tensors do not fit the architecture in its JSON \(RuntimeError: .*decoder"):
        load_player("task_policy", preset=TT, seat=0, checkpoint=half)
    bad = make_task_checkpoint(tmp_path / "bad", prior="tiny", actor_hidden=(8,))
    blob = bytearray(bad.with_suffix(".safetensors").read_bytes())
    blob[-5] ^= 0xFF
    bad.with_suffix(".safetensors").write_bytes(bytes(blob))
    with pytest.raises(InputFileError, match=r"bad\.safetensors: tensor file does not match its JSON"):
        load_player("task_policy", preset=TT, seat=0, checkpoint=bad)
    junk = tmp_path / "junk.json"
    junk.write_text("{not json")
    with pytest.raises(InputFileError, match=r"junk\.json: not a JSON checkpoint description"):
        load_player("task_policy", preset=TT, seat=0, checkpoint=junk)
    with pytest.raises(InputFileError, match=r"nowhere\.json: checkpoint for player 0 \(task_policy\) not found"):
        load_player("task_policy", preset=TT, seat=0, checkpoint=tmp_path / "nowhere.json")
    with pytest.raises(ConfigError, match=r"needs a task-policy checkpoint"):
        load_player("task_policy", preset=TT, seat=0)
    with pytest.raises(InputFileError, match=r"prior_cpu\.json: a 'prior' checkpoint is no player"):
        generate_rally("table_tennis", seconds=1, checkpoints=[SHIPPED_PRIOR])  # no method: from the kind
    with pytest.raises(InputFileError, match=r"half\.json: tensors do not fit"):  # through the API
        generate_rally("table_tennis", seconds=1, method="task_policy", checkpoints=[ckpts["a"], half])


# --- fast path == module path == TaskPolicy ----------------------------------------------------

@pytest.mark.parametrize("name", ["a", "tiny"])
def test_fast_path_is_the_module_path_and_the_task_policy(ckpts, name):
    """Plain calls == nn.Module calls bit for bit, per seat (batch 1) and both seats (batch 2),
    and both == TaskPolicy.forward, the function the task stage trained and evaluates."""
    p = load_player("task_policy", preset=TT, seat=0, checkpoint=ckpts[name])
    gen = torch.Generator().manual_seed(3)
    for n in (1, 2, 5):
        obs = _obs(n, gen)
        obs["s_t"][:, 0] = obs["s_t"][:, 0].abs() + 0.5  # pelvis height
        p.fast = True
        fast = p.act(obs)
        p.fast = False
        slow = p.act(obs)
        with torch.inference_mode():
            ref = p.policy(obs["s_t"], obs["s_g"])
        assert fast.shape == (n, 69) and torch.equal(fast, slow) and torch.equal(slow, ref), n
        assert fast.abs().max() > 1e-3  # pi_h and the prior really produce something
    seats = {k: v.reshape(1, 2, -1) for k, v in _obs(2, gen).items()}
    p.fast = True
    both = p.act_seats(seats)
    p.fast = False
    assert both.shape == (1, 2, 69) and torch.equal(both, p.act_seats(seats))
    with torch.inference_mode():
        assert torch.equal(both[0], p.policy(seats["s_t"][0], seats["s_g"][0]))


def test_pi_h_steers_z_around_the_prior_mean(ckpts):
    """z - mu_R(s_t) is pi_h's output: zero it and the player acts as the prior's mean does."""
    p = load_player("task_policy", preset=TT, seat=0, checkpoint=ckpts["a"])
    obs = _obs(2, torch.Generator().manual_seed(4))
    with torch.inference_mode():
        z = p.latent(obs["s_t"], obs["s_g"])
        mu = p.policy.prior.prior_mean(obs["s_t"])
        assert torch.equal(z - mu, p.policy.residual(obs["s_t"], obs["s_g"]) + mu - mu)
        assert (z - mu).abs().max() > 1e-2
        p.policy.actor.net.out.weight.zero_()
        p.policy.actor.net.out.bias.zero_()
        p._fast_fn = None
        assert torch.equal(p.act(obs), p.policy.prior.decode(obs["s_t"], mu))


def test_adjust_hook_is_applied_on_both_paths(ckpts):
    """How the LMA stage plugs in: z + eta * dz, the same on the module and the fast path."""

    class Nudged(LatentPlayer):
        def adjust(self, z, obs):
            return z + 0.5 * obs["s_mi"][..., :1]

        def _adjust_fast(self, z, obs):
            return z + 0.5 * obs["s_mi"][..., :1]

    base = load_player("task_policy", preset=TT, seat=0, checkpoint=ckpts["a"])
    p = Nudged(policy=base.policy, share_key="nudged")
    obs = _obs(2, torch.Generator().manual_seed(5))
    fast = p.act(obs)
    p.fast = False
    assert torch.equal(fast, p.act(obs)) and not torch.equal(fast, base.act(obs))


# --- rallies -----------------------------------------------------------------------------------

def test_rally_metadata_names_the_players_and_their_checkpoints(pair, ckpts):
    assert pair.meta["method"] == "task_policy" and pair.meta["body"] == "simulated"
    for seat, key in enumerate("ab"):
        pl = pair.meta["players"][seat]
        assert pl["method"] == "task_policy" and pl["kind"] == "trained" and pl["body"] == "simulated"
        assert pl["checkpoint"] == str(ckpts[key])
        assert pl["checkpoint_sha256"] == hashlib.sha256(ckpts[key].read_bytes()).hexdigest()
        assert pl["tensors_sha256"] == json.loads(ckpts[key].read_text())["tensors_sha256"]
        assert pl["random_weights"] is True and "no adjuster" in pl["latent"]
        assert f"task_policy [{key}.json sha256 {pl['checkpoint_sha256'][:12]}] [random weights]" == pair.summary()["players"][seat]
    assert "z = mu_R(s_t) + pi_h(s_t, s_g), no adjuster" in pair.meta["notes"]
    assert pair.num_frames == 91


def test_same_seed_same_rally_and_fast_is_the_reference(pair, ckpts, tmp_path):
    """Bit-identical on a rerun, and the shipped path (RallyEnv + plain calls) equals the batched
    reference (SportVecEnv + nn.Module calls), both with two checkpoints and with one shared."""
    kw = dict(seconds=3.0, seed=5, method="task_policy", checkpoints=[ckpts["a"], ckpts["b"]])
    again = generate_rally("table_tennis", **kw)
    ref = generate_rally("table_tennis", overrides=["fast=false"], **kw)
    for name, arr in pair.arrays().items():
        assert np.array_equal(arr, again.arrays()[name]) and np.array_equal(arr, ref.arrays()[name]), name
    assert pair.meta == again.meta
    # meta.request differs from the reference's by the "fast=false" override itself
    assert {k: v for k, v in pair.meta.items() if k != "request"} == {k: v for k, v in ref.meta.items() if k != "request"}
    assert pair.save(tmp_path / "x.npz").read_bytes() == again.save(tmp_path / "y.npz").read_bytes()
    one = dict(seconds=2.0, seed=6, checkpoints=[ckpts["a"]])  # method from the checkpoint's kind
    fast1, ref1 = generate_rally("table_tennis", **one), generate_rally("table_tennis", overrides=["fast=false"], **one)
    assert fast1.meta["players"][1]["checkpoint"] == str(ckpts["a"])
    for name, arr in fast1.arrays().items():
        assert np.array_equal(arr, ref1.arrays()[name]), name
    assert not np.array_equal(fast1.root_pos, generate_rally("table_tennis", **{**one, "seed": 7}).root_pos)


def test_seat_one_sees_the_mirrored_world_as_seat_zero(ckpts):
    """Turn a mid-rally world 180 degrees about z and swap the players: seat 1 then observes what
    seat 0 observed (egocentric observations; float rounding only) and plays the same action."""
    env = RallyEnv(TT, seed=2)
    env.reset(seed=2)
    gen = torch.Generator().manual_seed(0)
    for _ in range(8):
        env.step(0.3 * torch.randn(1, 2, 69, generator=gen))
    ix, st = env.index, env.backend.numpy_state()
    qpos, qvel = st["qpos"].copy(), st["qvel"].copy()
    env.backend.write_state(_WORLD0, qpos, qvel)  # body poses from this qpos (after a step they lag a substep)
    env._read()
    before = env.observe()
    flip = np.array([-1.0, -1.0, 1.0])

    def turn_q(q):  # (0, 0, 0, 1) * q: 180 degrees about world z
        w, x, y, z = q
        return np.array([-z, -y, x, w])

    new_q, new_v = qpos.copy(), qvel.copy()
    for p in range(2):
        src, dst = ix.players[1 - p], ix.players[p]
        pq, pv = qpos[0, src.qpos], qvel[0, src.qvel]
        new_q[0, dst.qpos] = np.concatenate([pq[:3] * flip, turn_q(pq[3:7]), pq[7:]])
        new_v[0, dst.qvel] = np.concatenate([pv[:3] * flip, pv[3:]])  # free-joint angular velocity is local
    bq, bv = qpos[0, ix.ball_qpos], qvel[0, ix.ball_qvel]
    new_q[0, ix.ball_qpos] = np.concatenate([bq[:3] * flip, turn_q(bq[3:7])])
    new_v[0, ix.ball_qvel] = np.concatenate([bv[:3] * flip, bv[3:]])
    targets = [env.ball_target_xy(p) for p in range(2)]
    selfs = [list(t) for t in env.self_target]
    hist = [list(h[0]) for h in env.history]
    env.backend.write_state(_WORLD0, new_q, new_v)
    env._read()
    for p in range(2):
        env.set_ball_target(p, (-targets[1 - p][0], -targets[1 - p][1]))
        env.self_target[p] = [-selfs[1 - p][0], -selfs[1 - p][1], selfs[1 - p][2]]
        h = hist[1 - p]
        env.history[p].clear()
        env.history[p].append([-h[0], -h[1], h[2], -h[3], -h[4], h[5]])
    after = env.observe()
    env.close()
    for k in ("s_t", "s_g", "s_mi"):
        for p in range(2):
            np.testing.assert_allclose(after[k][0, 1 - p], before[k][0, p], atol=2e-4, err_msg=k)
    assert before["s_g"][0, 0, :3].norm() > 0.5  # the ball is somewhere: not a trivially symmetric state
    player = load_player("task_policy", preset=TT, seat=0, checkpoint=ckpts["a"])
    a_before = player.act_seats(before)
    a_after = player.act_seats(after)
    np.testing.assert_allclose(a_after[0, 1], a_before[0, 0], atol=2e-3)
    np.testing.assert_allclose(a_after[0, 0], a_before[0, 1], atol=2e-3)


def test_planned_targets_reach_the_trained_players_s_g(ckpts, monkeypatch):
    """Each planned target is p_ball* of its hitter's s_g: the last 3 numbers of s_g are
    p_ball* - pelvis in the heading frame, so their length is |target - pelvis| (any yaw)."""
    seen = []
    orig = LatentPlayer.act_seats

    def spy(self, obs):
        env = self._env_for_test
        bp = env._s["body_pos32"][0, :, 0].astype(np.float64)
        seen.append((obs["s_g"][0].clone().numpy(), env.ball_target[0].clone().numpy(), bp))
        return orig(self, obs)

    orig_bind = LatentPlayer.bind

    def bind(self, env, seat):
        self._env_for_test = env
        orig_bind(self, env, seat)

    monkeypatch.setattr(LatentPlayer, "act_seats", spy)
    monkeypatch.setattr(LatentPlayer, "bind", bind)
    r = generate_rally("table_tennis", seconds=1.0, seed=1, checkpoints=[ckpts["a"]], shot_plan="0.9,0.4;-0.8,-0.45")
    assert len(r.shots) == 2 and len(seen) == 30
    for s_g, target, pelvis in seen:
        assert np.allclose(target[0, :2], [0.9, 0.4]) and np.allclose(target[1, :2], [-0.8, -0.45])  # not hit yet
        for p in range(2):
            d = target[p] - pelvis[p]
            assert np.isclose(np.linalg.norm(s_g[p, 12:15]), np.linalg.norm(d), atol=1e-5)
            assert np.isclose(s_g[p, 14], d[2], atol=1e-6)


def test_tennis_match_with_a_task_policy(ckpts):
    r = generate_rally("tennis", seconds=1.0, seed=0, mode="match", checkpoints=[ckpts["tennis"]])
    assert r.meta["sport"] == "tennis" and r.meta["mode"] == "match" and r.meta["body"] == "simulated"
    assert r.meta["players"][1]["checkpoint"] == str(ckpts["tennis"]) and r.num_frames == 31
    assert np.all(r.root_pos[0, 0, :1] < 0) and np.all(r.root_pos[0, 1, :1] > 0)  # each on its own side


def test_trained_rally_exports_valid_usd(pair, tmp_path):
    stage = Usd.Stage.Open(str(pair.to_usd(tmp_path / "trained.usd", fps=24)))
    errors = validation_errors(stage)
    assert errors == [], [e.GetMessage() for e in errors]
    assert stage.GetEndTimeCode() == 72  # 3 s at 24 fps


# --- defaults from presets/rally.toml ----------------------------------------------------------

def _preset(tmp_path, ckpt, **qualify) -> str:
    lines = [f'extends = "{PRESETS_DIR / "rally.toml"}"', "[[players.table_tennis.prefer]]", 'method = "task_policy"',
             f'checkpoints = ["{ckpt}"]', 'note = "test preset"', "[qualify]", "seconds = 2.0"]
    lines += [f"{k} = {v}" for k, v in qualify.items()]
    path = tmp_path / "rally_test.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_shipped_task_policy_becomes_the_default_only_if_it_rallies(ckpts, tmp_path):
    # random weights do not rally: the default stays scripted and the note says why
    r = generate_rally("table_tennis", seconds=0.5, seed=0, preset=_preset(tmp_path, ckpts["a"]))
    note = r.meta["players"][0]["note"]
    assert r.meta["players"][0]["method"] == "scripted" and note.startswith("fallback: scripted rackets until a shipped trained preset qualifies; ")
    assert "task_policy a.json did not qualify (longest rally" in note and "2 s qualifying rally (seed 0)" in note
    # a bar it passes: the trained players are the default, with the verdict in the note
    easy = _preset(tmp_path, ckpts["a"], min_longest_rally=0, min_hits_per_player=0)
    r = generate_rally("table_tennis", seconds=0.5, seed=0, preset=easy)
    pl = r.meta["players"][0]
    assert pl["method"] == "task_policy" and pl["checkpoint"] == str(ckpts["a"])
    assert pl["note"].startswith("test preset; qualified: longest rally ")
    # not shipped: silently the fallback; a method without checkpoints plays the shipped ones
    r = generate_rally("table_tennis", seconds=0.5, seed=0, preset=_preset(tmp_path, tmp_path / "absent.json"))
    assert r.meta["players"][0]["note"] == "fallback: scripted rackets until a shipped trained preset qualifies; kinematic body, no simulated humanoid"
    r = generate_rally("table_tennis", seconds=0.5, seed=0, preset=_preset(tmp_path, ckpts["b"]), method="task_policy")
    assert r.meta["players"][1]["checkpoint"] == str(ckpts["b"]) and "note" not in r.meta["players"][1]



def test_a_match_only_entry_serves_match_mode_only(ckpts, tmp_path):
    """`modes = ["match"]` (players trained on the competitive task): the default of --mode match,
    skipped in cooperative rallies, and first for a method named without checkpoints in a match."""
    lines = [f'extends = "{PRESETS_DIR / "rally.toml"}"', "players.table_tennis.prefer = [",
             f'  {{ method = "task_policy", checkpoints = ["{ckpts["a"]}"], modes = ["match"], note = "match players" }},',
             f'  {{ method = "task_policy", checkpoints = ["{ckpts["b"]}"], note = "rally players" }},', "]",
             "[qualify]", "seconds = 1.0", "min_longest_rally = 0", "min_hits_per_player = 0"]
    preset = tmp_path / "modes.toml"
    preset.write_text("\n".join(lines) + "\n")
    rally = generate_rally("table_tennis", seconds=0.5, seed=0, preset=str(preset)).meta["players"][0]
    match = generate_rally("table_tennis", seconds=0.5, seed=0, preset=str(preset), mode="match").meta["players"][0]
    assert rally["checkpoint"] == str(ckpts["b"]) and rally["note"].startswith("rally players; qualified")
    assert match["checkpoint"] == str(ckpts["a"]) and match["note"].startswith("match players; qualified")
    named = generate_rally("table_tennis", seconds=0.5, seed=0, preset=str(preset), mode="match", method="task_policy")
    assert named.meta["players"][0]["checkpoint"] == str(ckpts["a"])
    named = generate_rally("table_tennis", seconds=0.5, seed=0, preset=str(preset), method="task_policy")
    assert named.meta["players"][0]["checkpoint"] == str(ckpts["b"])  # the rally entry before the match one

def test_qualifying_verdict_is_reused_from_disk_by_a_new_process(ckpts, tmp_path, monkeypatch):
    from lma_core.rally import generate as gen

    monkeypatch.setenv("LMA_CACHE_DIR", str(tmp_path / "cache"))
    preset = _preset(tmp_path, ckpts["a"])
    first = generate_rally("table_tennis", seconds=0.5, seed=0, preset=preset).meta["players"][0]["note"]
    assert "did not qualify" in first and (tmp_path / "cache" / "qualify_verdicts.json").is_file()
    monkeypatch.setattr(gen, "_QUALIFIED", {})  # what a new process starts with

    def no_rally(*a, **k):
        raise AssertionError("the qualifying rally ran again")

    real = gen.generate_rally
    monkeypatch.setattr(gen, "generate_rally", no_rally)
    assert real("table_tennis", seconds=0.5, seed=0, preset=preset).meta["players"][0]["note"] == first
    # other qualifying settings are another verdict: the rally runs again
    monkeypatch.setattr(gen, "_QUALIFIED", {})
    with pytest.raises(AssertionError, match="ran again"):
        real("table_tennis", seconds=0.5, seed=0, preset=_preset(tmp_path, ckpts["a"], seed=1))


def test_shipped_presets_rally_if_present():
    """Whatever presets/rally.toml prefers and presets/weights/ holds decides the default: if the
    lead's trained table-tennis task policy ships, a default rally plays it or says why not."""
    r = generate_rally("table_tennis", seconds=0.5, seed=0)
    pl = r.meta["players"][0]
    shipped = PRESETS_DIR / "weights" / "task_table_tennis_cpu.json"
    if not shipped.is_file():
        assert pl["method"] == "scripted" and "qualif" not in pl["note"]
    elif pl["method"] == "task_policy":
        assert "qualified: " in pl["note"]
    else:
        assert "did not qualify" in pl["note"]


# --- command line ------------------------------------------------------------------------------

def test_lma_rally_with_two_task_policies(ckpts, tmp_path):
    out = tmp_path / "tp.usd"
    res = CliRunner().invoke(app, ["rally", "--method", "task_policy", "--checkpoint", str(ckpts["a"]),
                                   "--checkpoint", str(ckpts["b"]), "--seconds", "1", "--seed", "3",
                                   "--out", str(out), "--no-preview", "--no-bvh", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["players"][0].startswith("task_policy [a.json sha256 ") and doc["players"][1].startswith("task_policy [b.json")
    assert doc["frames"] == 31 and validation_errors(Usd.Stage.Open(str(out))) == []
    res = CliRunner().invoke(app, ["rally", "--method", "task_policy", "--checkpoint", str(ckpts["tennis"]),
                                   "--seconds", "1", "--out", str(tmp_path / "x.usd")])
    assert res.exit_code == 2 and "tennis.json: task policy was trained for 'tennis'" in res.output
    assert "Traceback" not in res.output
