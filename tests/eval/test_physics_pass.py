"""The physics pass over latent-tier rallies (``lma_core.eval.physics_pass``): the hit accounting on
hand-counted cases, the shipped tracker on a standing reference, the report of a short latent
rally through the CLI, and clean errors for bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from lma_core.cli.main import app
from lma_core.eval import physics_pass as pp
from lma_core.eval.config import PhysicsPassConfig
from lma_core.models.kinematic_pose import rest_pose
from lma_core.rally.format import Events, Rally
from lma_core.skeleton.fk import forward_kinematics_np
from lma_core.train.tracker import load_tracker

TRACKER = "presets/weights/tracker_cpu.json"
TASK = "presets/weights/task_latent_table_tennis_cpu.json"
FPS = 30.0


def standing_rally(frames: int, events: Events | None = None) -> Rally:
    """Both players in the ready stance at the table ends (player 1 facing -x), not moving; the
    ball starts at rest high above player 0's side of the floor, out of every racket's reach."""
    poses = [rest_pose((1,), yaw=yaw, xy=torch.tensor([[x, 0.0]])) for x, yaw in ((-2.0, 0.0), (2.0, math.pi))]
    lq = np.stack([p.local_quat[0].double().numpy() for p in poses])  # (2, 24, 4)
    root = np.stack([p.root_pos[0].double().numpy() for p in poses])
    local_quat = np.repeat(lq[None], frames, 0)
    root_pos = np.repeat(root[None], frames, 0)
    body_pos, body_quat = forward_kinematics_np(local_quat, root_pos)
    unit = np.tile([1.0, 0, 0, 0], (frames, 1))
    return Rally(root_pos=root_pos, local_quat=local_quat, body_pos=body_pos, body_quat=body_quat,
                 ball_pos=np.tile([-1.0, 2.5, 3.0], (frames, 1)), ball_quat=unit,
                 racket_pos=body_pos[:, :, 23], racket_quat=np.repeat(unit[:, None], 2, 1),
                 offsets=np.zeros((2, 24, 3)), betas=np.zeros((2, 10)), events=events or Events.empty(),
                 meta={"sport": "table_tennis", "fps": FPS})


# --- hit accounting on constructed cases (no physics) -------------------------------------

def test_contact_onsets_count_a_touch_lasting_several_steps_once():
    touch = np.array([0, 1, 1, 0, 0, 1, 0, 1, 1, 1], bool)
    assert pp.contact_onsets(touch).tolist() == [1, 5, 7]  # three touches: frames 1-2, 5, 7-9


def test_match_hits_pairs_same_player_within_the_window_once():
    kin = [(10, 0), (12, 0), (30, 1), (50, 0)]
    sim = [(11, 0), (31, 0), (33, 1), (52, 1)]
    # (10, 0) <- 11 (|1| <= 2); (12, 0): 11 is taken, nothing else of player 0 within 2 frames;
    # (30, 1) <- nothing (33 is 3 frames away; 31 is player 0's); (50, 0) <- nothing (52 is player 1's)
    assert pp.match_hits(kin, sim, window=2) == [11, None, None, None]
    assert pp.match_hits(kin, sim, window=3) == [11, None, 33, None]


def test_points_are_cut_at_reset_events():
    ev = Events.from_list([(5, "hit", 0, [0, 0, 1]), (12, "reset", -1, [0, 0, 1]), (20, "reset", -1, [0, 0, 1])])
    spans = pp.point_spans(standing_rally(30, ev))
    assert [(s.start, s.end) for s in spans] == [(0, 12), (12, 20), (20, 30)]


def test_summary_counts_surviving_hits_by_hand():
    """Three kinematic hits, hand-counted against a constructed simulation of 40 frames, one point."""
    ev = Events.from_list([(5, "hit", 0, [0, 0, 1]), (15, "hit", 1, [0, 0, 1]), (30, "hit", 0, [0, 0, 1])])
    rally = standing_rally(40, ev)
    T = rally.num_frames
    touch = np.zeros((T, 2), bool)
    touch[6:8, 0] = True    # player 0 touches at 6-7: one hit 1 frame after the kinematic 5 -> survives
    touch[19, 1] = True     # player 1 at 19: 4 frames after 15 -> outside the window, does not survive
    touch[31, 0] = True     # player 0 at 31, 1 frame after 30, but fallen (PHC) since 25 -> does not survive
    fail_phc = np.zeros((T, 2), bool)
    fail_phc[25:, 0] = True
    fail_strict = np.zeros((T, 2), bool)
    fail_strict[20:, 0] = True
    err = np.full((T, 2), 100.0)
    res = pp.PassResult(mpjpe_mm=err, fail_strict=fail_strict, fail_phc=fail_phc, racket_pos=np.zeros((T, 2, 3)),
                        ball_pos=rally.ball_pos.copy(), racket_touch=touch, spans=pp.point_spans(rally), unstable_frames=[])
    doc = pp.summarise(rally, res, window=2)
    p0, p1 = doc["players"]
    assert [h["survived"] for h in doc["hits"]] == [True, False, False]
    assert (p0["hits_kinematic"], p0["hits_surviving"], p0["racket_touches_simulated"]) == (2, 1, 2)
    assert (p1["hits_kinematic"], p1["hits_surviving"], p1["racket_touches_simulated"]) == (1, 0, 1)
    assert p0["first_fall_frame_strict"] == 20 and p0["first_fall_frame_phc"] == 25
    assert p0["frames_tracked_strict"] == 20 and p1["frames_tracked_strict"] == 40 and p1["falls_phc"] == 0
    assert doc["hits"][2]["fallen_phc"] and doc["ball_flight_error_mm"] == 0.0


def test_player_view_reads_and_writes_its_own_player_only():
    from lma_core.sim.backend_factory import make_backend
    from lma_core.sim.scene import build_scene
    from lma_core.sim.sport import load_sport

    backend = make_backend(build_scene(load_sport("table_tennis"), 2, players="humanoid", with_ball=False), 1)
    view, pl = pp.PlayerView(backend, 1), backend.index.players
    before = backend.state().qpos.clone()
    q = before[:, pl[1].qpos].clone()
    q[:, 0] += 0.5  # player 1's pelvis half a metre along x
    view.write_state(torch.zeros(1, dtype=torch.long), q, torch.zeros(1, 75, dtype=torch.float64))
    after = backend.state()
    assert torch.equal(after.qpos[:, pl[0].qpos], before[:, pl[0].qpos])
    assert float(after.qpos[0, pl[1].qpos][0] - before[0, pl[1].qpos][0]) == pytest.approx(0.5)
    assert torch.equal(view.state().body_pos[:, 0], after.body_pos[:, 1]) and view.state().body_pos.shape[1] == 1
    backend.close()


# --- the shipped tracker ------------------------------------------------------------------

@pytest.fixture(scope="module")
def tracker():
    torch.set_num_threads(1)
    policy, meta = load_tracker(TRACKER)
    return policy, pp.tracker_env_config(meta, "tracker_cpu", 1)


def test_shipped_tracker_stands_on_a_standing_reference(tracker):
    """Measured (presets/weights/tracker_cpu): on a standing reference in the sport scene both
    ready-stance players pass both tests for all of 5 s; MPJPE rises to ~66 mm in 0.5 s and stays.
    Checked here over 1.5 s (45 frames): no fall, MPJPE under 80 mm, and the two players (the scene
    turned half a circle) alike, so each view drives and reads its own player."""
    policy, env_cfg = tracker
    res = pp.simulate(standing_rally(45), policy, env_cfg)
    assert not res.fail_strict.any() and not res.fail_phc.any()
    assert np.all(np.isfinite(res.mpjpe_mm)) and res.mpjpe_mm[0].max() < 1e-3  # reference-state start
    assert res.mpjpe_mm[1:].min() > 0 and res.mpjpe_mm.max() < 80.0
    np.testing.assert_allclose(res.mpjpe_mm[:, 0], res.mpjpe_mm[:, 1], atol=1.0)
    assert not res.racket_touch.any() and not res.unstable_frames


# --- a short latent rally through the CLI -------------------------------------------------

@pytest.fixture(scope="module")
def latent_rally(tmp_path_factory):
    from lma_core.rally.generate import generate_rally

    path = tmp_path_factory.mktemp("physics_pass") / "latent.npz"
    generate_rally("table_tennis", checkpoints=[TASK], seconds=2.5, seed=0).save(path)
    return path


def test_ball_world_replays_the_rally_with_its_own_bodies(latent_rally):
    """Driven by the rally's own (kinematic) poses, the pass's ball world gives back the recorded
    ball and every recorded hit at its frame: the pass's ball differs only through the bodies."""
    from lma_core.eval.physics_pass_ball import BallWorld, pose_vector
    from lma_core.sim.backend import contact_kind
    from lma_core.sim.sport import load_sport

    rally = Rally.load(latent_rally)
    world = BallWorld(load_sport("table_tennis"))
    lq, rp = torch.from_numpy(rally.local_quat), torch.from_numpy(rally.root_pos)
    ball, touch = np.zeros((rally.num_frames, 3)), np.zeros((rally.num_frames, 2), bool)
    for s in pp.point_spans(rally):
        world.start(pose_vector(rp[s.start], lq[s.start]), rally.ball_pos[s.start], rally.ball_pos[s.start + 1])
        ball[s.start] = world.state().ball_pos[0].numpy()
        for f in range(s.start + 1, s.end):
            world.step(pose_vector(rp[f], lq[f]))
            st = world.state()
            ball[f] = st.ball_pos[0].numpy()
            touch[f] = [bool(st.ball_contact[0, contact_kind(f"racket_{p}")]) for p in range(2)]
    world.close()
    np.testing.assert_allclose(ball, rally.ball_pos, atol=1e-4)
    replayed = sorted((int(f), p) for p in range(2) for f in pp.contact_onsets(touch[:, p]))
    assert replayed == sorted(pp.kinematic_hits(rally)) and len(replayed) >= 1


def test_cli_writes_the_report_and_figure(latent_rally, tmp_path):
    out = tmp_path / "pass"
    r = CliRunner().invoke(app, ["eval", "physics-pass", "--rally", str(latent_rally), "--tracker", TRACKER,
                                 "--out", str(out), "--progress", "none", "--set", "physics_pass.ground_baseline=false"])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "physics_pass.json").read_text())
    assert (out / "physics_pass.png").stat().st_size > 0
    T = doc["frames"]
    assert T == Rally.load(latent_rally).num_frames == 76
    assert len(doc["players"]) == 2 and len(doc["samples"]["mpjpe_mm"]) == 2
    for p, pl in enumerate(doc["players"]):
        for key in ("mpjpe_mm_mean", "mpjpe_mm_p95", "first_fall_frame_strict", "first_fall_frame_phc",
                    "frames_tracked_strict", "frames_tracked_phc", "hits_kinematic", "hits_surviving", "points"):
            assert key in pl
        e = np.array(doc["samples"]["mpjpe_mm"][p], float)
        starts = [q["start_frame"] for q in pl["points"]]  # reference-state starts: zero error there
        assert e.shape == (T,) and np.all(np.isfinite(e)) and np.all(np.delete(e, starts) > 0)
        assert 0 < pl["mpjpe_mm_mean"] <= pl["mpjpe_mm_p95"]
        assert 0 <= pl["hits_surviving"] <= pl["hits_kinematic"]
    assert sum(pl["hits_kinematic"] for pl in doc["players"]) == len(doc["hits"])


@pytest.mark.parametrize("what", ["missing_rally", "corrupt_rally", "missing_tracker", "corrupt_tracker"])
def test_bad_input_is_one_clean_line(what, tmp_path):
    rally, tracker = tmp_path / "r.npz", TRACKER
    standing_rally(3).save(rally)
    if what == "missing_rally":
        rally = tmp_path / "nope.npz"
    elif what == "corrupt_rally":
        rally.write_bytes(b"not a zip")
    elif what == "missing_tracker":
        tracker = str(tmp_path / "nope.json")
    else:
        tracker = str(tmp_path / "t.json")
        (tmp_path / "t.json").write_text('{"format": "lma-checkpoint", ')
    r = CliRunner().invoke(app, ["eval", "physics-pass", "--rally", str(rally), "--tracker", tracker,
                                 "--out", str(tmp_path / "o"), "--progress", "none"])
    assert r.exit_code == 2
    assert "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1
    assert ("nope" in r.output) if what.startswith("missing") else ("not a" in r.output)


def test_config_rejects_a_negative_window():
    with pytest.raises(ValueError, match="hit_window_frames"):
        PhysicsPassConfig(hit_window_frames=-1)
