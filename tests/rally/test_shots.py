"""Shot-plan parsing and checks: hitters from the target's side, clear messages for bad plans."""

from __future__ import annotations

import numpy as np
import pytest

from lma_core.errors import ConfigError
from lma_core.rally.shots import check_plan, parse_shots, plan_from


def test_hitter_follows_from_the_target_side_or_is_given():
    p = parse_shots(" 0.9,0.3 ; -0.8,-0.2;1:-0.5,0.6; ")
    np.testing.assert_allclose(p.targets, [[0.9, 0.3], [-0.8, -0.2], [-0.5, 0.6]])
    assert list(p.players) == [0, 1, 1] and len(p) == 3
    q = plan_from([(0.5, 0.1), (-0.4, 0.2)])
    assert list(q.players) == [0, 1]
    check_plan(p, 2.74, 1.525)


@pytest.mark.parametrize("text,message", [
    ("", r"expected at least one 'x,y' target"),
    ("0.9", r"shots\[0\]: expected 'x,y' in metres, found '0.9'"),
    ("0.9,a", r"shots\[0\]: expected 'x,y'"),
    ("2:0.9,0.1", r"shots\[0\]: player must be 0 or 1, found '2'"),
    ("0.9,nan", r"shots\[0\]: expected 'x,y'"),
])
def test_parse_errors(text, message):
    with pytest.raises(ConfigError, match=message):
        parse_shots(text)


def test_plan_bounds():
    with pytest.raises(ConfigError, match=r"shots\[0\]: target \(1.5, 0\) lies outside the playing area \|x\| <= 1.37"):
        check_plan(parse_shots("1.5,0"), 2.74, 1.525)
    with pytest.raises(ConfigError, match=r"player 1 must aim into the opponent's half \(x < 0\), found x = 0.5"):
        check_plan(parse_shots("1:0.5,0"), 2.74, 1.525)
    with pytest.raises(ConfigError, match=r"2 targets but 1 players"):
        plan_from([(0.5, 0), (-0.5, 0)], players=[0])
