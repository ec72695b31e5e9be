"""s_t / s_g / s_mi against a slow per-body scipy reference, plus the invariances the paper relies on."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from lma_core.sim.observations import (
    OPPONENT_DIM, PROPRIO_DIM, TASK_DIM, OpponentHistory, opponent_obs, proprio_obs, task_obs,
)
from lma_core.skeleton.rotations import quat_mul, quat_rotate, sixd_to_matrix


def _random_state(n: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(n, 24, 4, generator=g, dtype=torch.float64)
    q = q / q.norm(dim=-1, keepdim=True)
    pos = torch.randn(n, 24, 3, generator=g, dtype=torch.float64)
    pos[..., 2] += 1.0
    return {
        "body_pos": pos,
        "body_quat": q,
        "body_linvel": torch.randn(n, 24, 3, generator=g, dtype=torch.float64),
        "body_angvel": torch.randn(n, 24, 3, generator=g, dtype=torch.float64),
        "ball_pos": torch.randn(n, 3, generator=g, dtype=torch.float64),
        "ball_vel": torch.randn(n, 3, generator=g, dtype=torch.float64),
        "racket_pos": torch.randn(n, 3, generator=g, dtype=torch.float64),
        "self_target": torch.randn(n, 3, generator=g, dtype=torch.float64),
        "ball_target": torch.randn(n, 3, generator=g, dtype=torch.float64),
        "opp": torch.randn(n, 4, 6, generator=g, dtype=torch.float64),
    }


def _rot(q: np.ndarray) -> Rotation:
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])  # scipy is x, y, z, w


def _slow_proprio(pos, quat, lin, ang) -> np.ndarray:
    """One body at a time, with scipy rotations and an explicit yaw from the pelvis x axis."""
    x_axis = _rot(quat[0]).apply([1.0, 0.0, 0.0])
    yaw = math.atan2(x_axis[1], x_axis[0])
    inv = Rotation.from_euler("z", -yaw)
    out = [pos[0, 2]]
    for b in range(1, 24):
        out += list(inv.apply(pos[b] - pos[0]))
    for b in range(24):
        m = (inv * _rot(quat[b])).as_matrix()
        out += [m[0, 0], m[1, 0], m[2, 0], m[0, 2], m[1, 2], m[2, 2]]
    for b in range(24):
        out += list(inv.apply(lin[b]))
    for b in range(24):
        out += list(inv.apply(ang[b]))
    return np.array(out), inv


def test_dimensions():
    s = _random_state(5)
    assert PROPRIO_DIM == 358 and TASK_DIM == 15 and OPPONENT_DIM == 6
    st = proprio_obs(s["body_pos"], s["body_quat"], s["body_linvel"], s["body_angvel"])
    assert st.shape == (5, 358)
    root_q = s["body_quat"][:, 0]
    sg = task_obs(s["body_pos"][:, 0], root_q, s["ball_pos"], s["ball_vel"], s["racket_pos"],
                  s["self_target"], s["ball_target"])
    assert sg.shape == (5, 15)
    for h in (1, 4, 8):
        opp = torch.randn(5, h, 6, dtype=torch.float64)
        assert opponent_obs(s["body_pos"][:, 0], root_q, opp).shape == (5, 6 * h)
    # extra leading dims (worlds, players) broadcast
    st2 = proprio_obs(*(s[k].reshape(5, 1, 24, -1).expand(5, 2, 24, -1) for k in
                        ("body_pos", "body_quat", "body_linvel", "body_angvel")))
    assert st2.shape == (5, 2, 358) and torch.equal(st2[:, 0], st2[:, 1])


def test_matches_slow_reference():
    s = _random_state(6, seed=1)
    st = proprio_obs(s["body_pos"], s["body_quat"], s["body_linvel"], s["body_angvel"]).numpy()
    sg = task_obs(s["body_pos"][:, 0], s["body_quat"][:, 0], s["ball_pos"], s["ball_vel"], s["racket_pos"],
                  s["self_target"], s["ball_target"]).numpy()
    smi = opponent_obs(s["body_pos"][:, 0], s["body_quat"][:, 0], s["opp"]).numpy()
    for i in range(6):
        ref, inv = _slow_proprio(*(s[k][i].numpy() for k in ("body_pos", "body_quat", "body_linvel", "body_angvel")))
        np.testing.assert_allclose(st[i], ref, atol=1e-10)
        root = s["body_pos"][i, 0].numpy()
        g_ref = np.concatenate([inv.apply(s["ball_pos"][i].numpy() - root), inv.apply(s["ball_vel"][i].numpy()),
                                inv.apply(s["racket_pos"][i].numpy() - root),
                                inv.apply(s["self_target"][i].numpy() - root),
                                inv.apply(s["ball_target"][i].numpy() - root)])
        np.testing.assert_allclose(sg[i], g_ref, atol=1e-10)
        opp = s["opp"][i].numpy()
        m_ref = np.concatenate([np.concatenate([inv.apply(e[:3] - root), inv.apply(e[3:] - root)]) for e in opp])
        np.testing.assert_allclose(smi[i], m_ref, atol=1e-10)


def _yaw_quat(a: float) -> torch.Tensor:
    return torch.tensor([math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)], dtype=torch.float64)


@pytest.mark.parametrize("yaw,shift", [(0.7, (3.0, -2.0)), (-2.9, (-11.0, 0.5)), (math.pi, (0.0, 0.0))])
def test_invariant_to_world_yaw_and_translation(yaw, shift):
    s = _random_state(4, seed=2)
    qz = _yaw_quat(yaw)
    t = torch.tensor([shift[0], shift[1], 0.0], dtype=torch.float64)

    def move_p(p):
        return quat_rotate(qz.expand(*p.shape[:-1], 4), p) + t

    def move_v(v):
        return quat_rotate(qz.expand(*v.shape[:-1], 4), v)

    moved = {
        "body_pos": move_p(s["body_pos"]), "body_quat": quat_mul(qz.expand(4, 24, 4), s["body_quat"]),
        "body_linvel": move_v(s["body_linvel"]), "body_angvel": move_v(s["body_angvel"]),
        "ball_pos": move_p(s["ball_pos"]), "ball_vel": move_v(s["ball_vel"]),
        "racket_pos": move_p(s["racket_pos"]), "self_target": move_p(s["self_target"]),
        "ball_target": move_p(s["ball_target"]),
        "opp": torch.cat([move_p(s["opp"][..., :3]), move_p(s["opp"][..., 3:])], dim=-1),
    }
    for a, b in ((s, moved),):
        st_a = proprio_obs(a["body_pos"], a["body_quat"], a["body_linvel"], a["body_angvel"])
        st_b = proprio_obs(b["body_pos"], b["body_quat"], b["body_linvel"], b["body_angvel"])
        torch.testing.assert_close(st_a, st_b, atol=1e-9, rtol=0)
        args = ("ball_pos", "ball_vel", "racket_pos", "self_target", "ball_target")
        sg_a = task_obs(a["body_pos"][:, 0], a["body_quat"][:, 0], *(a[k] for k in args))
        sg_b = task_obs(b["body_pos"][:, 0], b["body_quat"][:, 0], *(b[k] for k in args))
        torch.testing.assert_close(sg_a, sg_b, atol=1e-9, rtol=0)
        torch.testing.assert_close(opponent_obs(a["body_pos"][:, 0], a["body_quat"][:, 0], a["opp"]),
                                   opponent_obs(b["body_pos"][:, 0], b["body_quat"][:, 0], b["opp"]),
                                   atol=1e-9, rtol=0)
    # a rotation that is not about z must change s_t (it is not a symmetry): the test can fail
    qx = torch.tensor([math.cos(0.3), math.sin(0.3), 0.0, 0.0], dtype=torch.float64)
    tilted = proprio_obs(quat_rotate(qx.expand(4, 24, 4), s["body_pos"]), quat_mul(qx.expand(4, 24, 4), s["body_quat"]),
                         s["body_linvel"], s["body_angvel"])
    assert (tilted - proprio_obs(s["body_pos"], s["body_quat"], s["body_linvel"], s["body_angvel"])).abs().max() > 1e-3


def test_6d_block_decodes_to_heading_frame_rotation():
    s = _random_state(3, seed=3)
    st = proprio_obs(s["body_pos"], s["body_quat"], s["body_linvel"], s["body_angvel"])
    sixd = st[:, 70:70 + 144].reshape(3, 24, 6)
    m = sixd_to_matrix(sixd)
    for i in range(3):
        _, inv = _slow_proprio(*(s[k][i].numpy() for k in ("body_pos", "body_quat", "body_linvel", "body_angvel")))
        for b in range(24):
            np.testing.assert_allclose(m[i, b].numpy(), (inv * _rot(s["body_quat"][i, b].numpy())).as_matrix(), atol=1e-10)
    # the pelvis seen in its own heading frame has zero yaw: its x axis has no y component
    assert m[:, 0, 1, 0].abs().max() < 1e-10


def test_all_finite_for_upright_and_degenerate_poses():
    s = _random_state(2, seed=4)
    q = s["body_quat"].clone()
    q[0, 0] = torch.tensor([math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])  # pelvis x axis straight down
    q[1, 0] = torch.tensor([1.0, 0.0, 0.0, 0.0])
    st = proprio_obs(s["body_pos"], q, s["body_linvel"], s["body_angvel"])
    assert torch.isfinite(st).all()
    st32 = proprio_obs(*(s[k].float() for k in ("body_pos",)), q.float(), s["body_linvel"].float(), s["body_angvel"].float())
    assert st32.dtype == torch.float32 and torch.isfinite(st32).all()


def test_opponent_history_ring():
    h = OpponentHistory(num_worlds=2, num_players=2, length=3, dtype=torch.float32, device=torch.device("cpu"))
    pelvis = torch.zeros(2, 2, 3)
    racket = torch.zeros(2, 2, 3)
    pelvis[:, 1, 0] = 1.0  # player 1 at x = 1
    cur = OpponentHistory.current(pelvis, racket)
    assert cur[:, 0, 0].tolist() == [1.0, 1.0] and cur[:, 1, 0].tolist() == [0.0, 0.0]  # p0 sees p1
    h.fill(cur, torch.tensor([True, True]))
    pelvis[:, 1, 0] = 2.0
    h.push(OpponentHistory.current(pelvis, racket))
    assert h.buf[0, 0, :, 0].tolist() == [2.0, 1.0, 1.0]  # newest first
    h.fill(OpponentHistory.current(pelvis, racket), torch.tensor([False, True]))
    assert h.buf[0, 0, :, 0].tolist() == [2.0, 1.0, 1.0] and h.buf[1, 0, :, 0].tolist() == [2.0, 2.0, 2.0]
