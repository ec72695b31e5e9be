"""The three physical checks pass on the shipped presets, and fail when the physics is broken
on purpose (so the checks can fail at all)."""

from __future__ import annotations

import pytest

from lma_core.sim import physics_checks as pc
from lma_core.sim.sport import load_sport


@pytest.mark.parametrize("sport, lo, hi", [("table_tennis", 0.21, 0.25), ("tennis", 1.35, 1.47)])
def test_rebound_within_the_rules(sport, lo, hi):
    r = pc.rebound(load_sport(sport))
    assert r["ok"] and lo <= r["rebound_height_m"] <= hi
    lo_e, hi_e = r["restitution_range"]
    assert hi_e - lo_e < 0.03  # where the ball first touches between steps barely matters


def test_rebound_target_of_table_tennis_is_near_23cm():
    assert pc.rebound(load_sport("table_tennis"))["rebound_height_m"] == pytest.approx(0.23, abs=0.01)


def test_rebound_check_fails_for_a_dead_table():
    r = pc.rebound(load_sport("table_tennis", ["scene.ball_surface.solref=[-360000.0, -400.0]"]))
    assert not r["ok"] and r["rebound_height_m"] < 0.21


@pytest.mark.parametrize("sport", ["table_tennis", "tennis"])
def test_fast_balls_never_pass_through(sport):
    r = pc.no_tunnelling(load_sport(sport))
    assert r["ok"], r
    assert set(r["cases"]) == {"racket_head_on", "racket_45deg", "net", "surface_down", "surface_45deg"}
    for case in r["cases"].values():
        assert case["touched"] and case["max_penetration_m"] < case["room_m"]


@pytest.mark.parametrize("sport", ["table_tennis", "tennis"])
def test_without_ball_substeps_the_ball_tunnels(sport):
    r = pc.no_tunnelling(load_sport(sport, ["physics.ball_refine_max=1"]))
    assert not r["ok"]
    assert not r["cases"]["racket_head_on"]["ok"] and not r["cases"]["net"]["ok"]


def _swing(preset, racket_v: float, ball_v: float, gap: float, steps: int = 6) -> dict:
    """A free racket moving at ``racket_v`` along its face normal (+x) meets a ball ``gap`` ahead
    moving at ``ball_v``: was the hit reported, is the ball still in front, and the restitution
    relative to the racket (what a swing, not a still face, asks of the ball sub-stepping)."""
    import torch

    _, be = pc._ball_world(preset, num_players=1)
    pl, ix = be.index.players[0], be.index
    st = be.state()
    qpos, qvel = st.qpos.clone(), st.qvel.clone()
    c = qpos[0, pl.qpos][:3].numpy().copy()
    r, h = preset.scene.ball.radius, preset.scene.racket.head_half_thickness
    qpos[0, ix.ball_qpos] = torch.tensor([c[0] + r + h + gap, c[1], c[2], 1, 0, 0, 0], dtype=qpos.dtype)
    qvel[0, ix.ball_qvel] = torch.tensor([ball_v, 0, 0, 0, 0, 0], dtype=qvel.dtype)
    qvel[0, pl.qvel] = torch.tensor([racket_v, 0, 0, 0, 0, 0], dtype=qvel.dtype)
    be.write_state(torch.arange(1), qpos, qvel)
    touched = False
    for _ in range(steps):
        be.step(None)
        touched |= bool(be.state().ball_contact[0, pc.contact_kind("racket_0")])
    st = be.state()
    rv, bv = float(st.racket_linvel[0, 0, 0]), float(st.ball_vel[0, 0])
    return {"touched": touched, "ahead": float(st.ball_pos[0, 0]) > float(st.racket_pos[0, 0, 0]),
            "restitution": (bv - rv) / (racket_v - ball_v)}


SWINGS = {"chasing": (14.0, 6.0, 0.25), "head_on": (10.0, -8.0, 0.4), "ball_at_rest": (15.0, 0.0, 0.3)}


@pytest.mark.parametrize("case", sorted(SWINGS))
def test_a_swinging_racket_hits_the_ball_with_a_physical_restitution(case):
    out = _swing(load_sport("table_tennis"), *SWINGS[case])
    assert out["touched"] and out["ahead"], out
    assert 0.6 < out["restitution"] < 1.0, out  # measured 0.78-0.84; fewer pieces per step gave 1.44 chasing


def test_without_ball_substeps_a_swing_goes_wrong():
    pre = load_sport("table_tennis", ["physics.ball_refine_max=1"])
    bad = [_swing(pre, *SWINGS[c]) for c in sorted(SWINGS)]
    assert any(not (o["touched"] and o["ahead"] and 0.6 < o["restitution"] < 1.0) for o in bad), bad


def test_pd_statue_stands_ten_seconds():
    r = pc.standing(load_sport("table_tennis"))
    assert r["ok"] and r["finite"] and r["max_drift_m"] < 0.05
    assert r["min_pelvis_height_m"] > 0.9 * r["start_pelvis_height_m"]


def test_statue_falls_with_phc_armature_at_this_timestep():
    """The measurement behind armature = 0.05 in the presets: 0.02 falls at dt 1/90."""
    r = pc.standing(load_sport("table_tennis", ["humanoid.armature=0.02"]))
    assert not r["ok"] and r["min_pelvis_height_m"] < 0.5


def test_cli_check_physics_prints_json_and_fails_on_broken_physics():
    import json

    from typer.testing import CliRunner

    from lma_core.cli.main import app

    ok = CliRunner().invoke(app, ["check", "physics", "--sport", "table_tennis"])
    assert ok.exit_code == 0, ok.output
    doc = json.loads(ok.stdout)
    assert doc["ok"] and doc["checks"][0]["rebound"]["ok"] and doc["checks"][0]["standing"]["ok"]
    bad = CliRunner().invoke(app, ["check", "physics", "--sport", "table_tennis", "--set", "physics.ball_refine_max=1"])
    assert bad.exit_code == 1 and not json.loads(bad.stdout)["checks"][0]["no_tunnelling"]["ok"]
    typo = CliRunner().invoke(app, ["check", "physics", "--sport", "table_tennis", "--set", "physics.timestepp=1"])
    assert typo.exit_code == 2
