"""Sport scenes: dimensions from the presets, contact filtering, index, player kinds, presets."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest

from lma_core.errors import ConfigError
from lma_core.sim.scene import build_scene
from lma_core.sim.sport import SportPreset, load_sport


def _geom(m, name):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)


def _collides(m, g1, g2) -> bool:
    """MuJoCo's dynamic filter (contype/conaffinity) or an explicit pair."""
    dyn = (m.geom_contype[g1] & m.geom_conaffinity[g2]) or (m.geom_contype[g2] & m.geom_conaffinity[g1])
    pair = any({int(a), int(b)} == {g1, g2} for a, b in zip(m.pair_geom1, m.pair_geom2))
    return bool(dyn) or pair


def test_table_tennis_dimensions():
    sc = build_scene(load_sport("table_tennis"), num_players=2)
    m, d = sc.model, sc.make_data()
    t = _geom(m, "table")
    assert d.geom_xpos[t, 2] + m.geom_size[t, 2] == pytest.approx(0.76)
    np.testing.assert_allclose(2 * m.geom_size[t, :2], [2.74, 1.525])
    n = _geom(m, "net")
    assert d.geom_xpos[n, 2] + m.geom_size[n, 2] - 0.76 == pytest.approx(0.1525)
    assert d.geom_xpos[n, 0] == 0.0
    b = sc.index.ball_geom
    assert m.geom_size[b, 0] == pytest.approx(0.02) and m.body_mass[sc.index.ball_body] == pytest.approx(0.0027)
    # hollow ball: I = 2/3 m r^2
    assert m.body_inertia[sc.index.ball_body, 0] == pytest.approx(2 / 3 * 0.0027 * 0.02**2, rel=1e-6)
    assert sc.index.control_dt == pytest.approx(1 / 30)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_tennis_dimensions_and_roles():
    sc = build_scene(load_sport("tennis"), num_players=2)
    m, d, ix = sc.model, sc.make_data(), sc.index
    n = _geom(m, "net")
    assert d.geom_xpos[n, 2] + m.geom_size[n, 2] == pytest.approx(1.0)
    assert ix.floor_geoms.size == 0 and list(ix.surface_geoms) == list(ix.ground_geoms) == [_geom(m, "court")]
    assert m.geom_size[ix.ball_geom, 0] == pytest.approx(0.032)
    assert d.xpos[ix.players[0].body_ids[0], 0] == pytest.approx(-13.0)


def test_only_meaningful_pairs_collide():
    sc = build_scene(load_sport("table_tennis"), num_players=2)
    m, ix = sc.model, sc.index
    body = [int(g) for pl in ix.players for g in pl.body_geoms]
    rackets = [pl.racket_geom for pl in ix.players]
    floor, table, net, ball = _geom(m, "floor"), _geom(m, "table"), _geom(m, "net"), ix.ball_geom
    assert not any(_collides(m, a, b) for a, b in itertools.combinations(body, 2))
    assert all(_collides(m, g, floor) for g in body)
    assert not any(_collides(m, g, x) for g in body for x in (table, net, *rackets))
    hands = [_geom(m, f"p{p}_R_Hand_geom") for p in range(2)]
    assert all(_collides(m, ball, x) for x in (*body, *rackets, floor, table, net) if x not in hands)
    assert not any(_collides(m, ball, h) for h in hands)  # the racket hand: the face covers it
    assert not any(_collides(m, r, x) for r in rackets for x in (floor, table, net))
    assert m.npair == 2 * 23 + 2 + 3


def test_all_contacts_variant_for_benchmarks():
    sc = build_scene(load_sport("table_tennis", ["physics.contact_filter=all"]), num_players=1)
    m, ix = sc.model, sc.index
    body = [int(g) for g in ix.players[0].body_geoms]
    assert _collides(m, body[1], body[5])  # L_Hip vs R_Hip
    assert _collides(m, body[0], _geom(m, "table"))


def test_ground_scene_has_no_ball_or_racket():
    sc = build_scene(SportPreset(), num_players=1, sport="ground")
    ix = sc.index
    assert ix.ball_body == -1 and ix.ball_qpos == slice(0, 0) and ix.players[0].racket_body == -1
    assert sc.model.nq == 76 and sc.model.nv == 75 and sc.model.nu == 69
    assert list(ix.floor_geoms) == list(ix.ground_geoms) and ix.surface_geoms.size == 0


def test_kinematic_rackets_float_and_face_the_net():
    sc = build_scene(load_sport("table_tennis"), num_players=2, players="kinematic_racket")
    m, d, ix = sc.model, sc.make_data(), sc.index
    assert m.nu == 0 and ix.kinematic and ix.actuators_per_player == 0
    assert all(pl.body_ids.size == 0 and pl.qpos.stop - pl.qpos.start == 7 for pl in ix.players)
    normals = [d.xmat[pl.racket_body].reshape(3, 3)[:, 2] for pl in ix.players]
    np.testing.assert_allclose(normals[0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(normals[1], [-1, 0, 0], atol=1e-12)
    start = d.xpos[[pl.racket_body for pl in ix.players]].copy()
    for _ in range(90):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(d.xpos[[pl.racket_body for pl in ix.players]], start, atol=1e-9)  # gravcomp


def test_index_addresses_are_consistent():
    sc = build_scene(load_sport("table_tennis"), num_players=2)
    m, ix = sc.model, sc.index
    for p, pl in enumerate(ix.players):
        jid = m.jnt_qposadr.tolist().index(pl.qpos.start)
        assert m.joint(jid).name == f"p{p}_root"
        assert [m.actuator(a).name for a in range(pl.actuators.start, pl.actuators.stop)][0] == f"p{p}_L_Hip_x"
        assert sorted(m.geom(int(g)).name for g in pl.foot_geoms) == sorted(f"p{p}_{b}_geom" for b in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe"))
        assert m.site(pl.racket_site).name == f"p{p}_racket_site"
    assert ix.ball_qpos.stop == m.nq and ix.ball_qvel.stop == m.nv
    np.testing.assert_allclose(sc.make_data().qpos[ix.ball_qpos][:3], [1.0, 0.0, 1.1])


def test_xml_round_trip():
    sc = build_scene(load_sport("tennis"), num_players=1)
    m2 = mujoco.MjModel.from_xml_string(sc.xml)
    assert (m2.nq, m2.nv, m2.nu, m2.ngeom, m2.npair) == (sc.model.nq, sc.model.nv, sc.model.nu, sc.model.ngeom, sc.model.npair)


@pytest.mark.parametrize("kw, words", [({"num_players": 3}, "num_players"), ({"players": "robot"}, "players"),
                                       ({"sport": "ground", "players": "kinematic_racket"}, "humanoids only"),
                                       ({"num_players": 2, "offsets": [None]}, "one per player")])
def test_bad_arguments(kw, words):
    with pytest.raises(ConfigError, match=words):
        build_scene(SportPreset(), **kw)


def test_load_sport_overrides_and_errors():
    p = load_sport("tennis", ["scene.ball.radius=0.03"])
    assert p.sport == "tennis" and p.scene.ball.radius == 0.03 and p.scene.kind == "court"
    with pytest.raises(ConfigError, match="unknown key"):
        load_sport("tennis", ["scene.colour=1"])
    with pytest.raises(ConfigError, match="control_hz"):
        load_sport("tennis", ["physics.n_substeps=4"])
