"""Optional air drag on the ball: the physics and the predictions (p_self*, landing) agree.

Off by default (SMPLOlympics never calls its drag code). With ``scene.ball.drag_coefficient``
set, MuJoCo's ellipsoid fluid model acts on the ball and ``ball.simulate`` integrates
``a = g - k |v| v`` with ``k = rho C_d pi r^2 / 2m``.
"""

from __future__ import annotations

import pytest
import torch

from lma_core.errors import ConfigError
from lma_core.sim.backend_mujoco import MujocoBackend
from lma_core.sim.ball import court_from_preset, simulate
from lma_core.sim.scene import build_scene
from lma_core.sim.sport import load_sport

START = (-3.0, 0.0, 5.0)


def _fly(preset, v0, steps):
    be = MujocoBackend(build_scene(preset, num_players=2, players="kinematic_racket"), 1, threads=1)
    st, ix = be.state(), be.index
    q, v = st.qpos.clone(), st.qvel.clone()
    q[:, ix.ball_qpos] = torch.tensor([*START, 1, 0, 0, 0], dtype=q.dtype)
    v[:, ix.ball_qvel] = torch.tensor([*v0, 0, 0, 0], dtype=v.dtype)
    be.write_state(torch.arange(1), q, v)
    for _ in range(steps):
        be.step(None)
    s = be.state()
    be.close()
    assert not s.ball_contact.any()  # a free flight, high above everything
    return s.ball_pos[0].double()


@pytest.mark.parametrize(("sport", "v0"), [("table_tennis", (6.0, 0.5, 2.0)), ("tennis", (25.0, 1.0, 4.0))])
def test_simulated_drag_matches_the_prediction(sport, v0):
    steps = 15  # 0.5 s
    still = load_sport(sport)
    air = load_sport(sport, ["scene.ball.drag_coefficient=0.5"])
    assert still.scene.ball.drag == 0.0 and air.scene.ball.drag > 0
    court = court_from_preset(air)
    pred, _ = simulate(court, torch.tensor([START], dtype=torch.float64), torch.tensor([v0], dtype=torch.float64),
                       steps * court.control_dt, 400, bounce=False)
    with_air, without = _fly(air, v0, steps), _fly(still, v0, steps)
    # the air really slows the ball: table tennis loses ~50 cm of 3 m, tennis ~1.2 m of 12.5 m
    assert without[0] - with_air[0] > (0.3 if sport == "table_tennis" else 0.8)
    # and the prediction follows the simulated flight (the residual is MuJoCo's step lag in z,
    # 2.7 cm here also without drag, plus ~2 % in k)
    assert (with_air - pred[-1, 0]).norm() < 0.04


def test_negative_drag_is_refused():
    with pytest.raises(ConfigError, match="drag_coefficient"):
        load_sport("table_tennis", ["scene.ball.drag_coefficient=-1"])
