"""The preset loader: unknown keys, wrong types, extends chains and overrides."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import pytest

from lma_core.config.loader import apply_overrides, from_dict, load_preset, read_toml
from lma_core.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class Inner:
    lr: float = 2e-5
    hidden: tuple[int, ...] = (64, 64)


@dataclass(frozen=True, kw_only=True)
class Outer:
    sport: Literal["table_tennis", "tennis"] = "table_tennis"
    steps: int = 10
    inner: Inner = field(default_factory=Inner)


def test_nested_tables_become_dataclasses():
    cfg = from_dict(Outer, {"sport": "tennis", "inner": {"lr": 1, "hidden": [8, 4]}})
    assert cfg.sport == "tennis" and cfg.inner.lr == 1.0 and cfg.inner.hidden == (8, 4)
    assert isinstance(cfg.inner.lr, float)


@pytest.mark.parametrize(
    "data, key, words",
    [
        ({"stpes": 3}, "stpes", "unknown key"),
        ({"steps": 1.5}, "steps", "expected an integer"),
        ({"steps": True}, "steps", "expected an integer"),
        ({"sport": "golf"}, "sport", "expected one of"),
        ({"inner": {"lr": "fast"}}, "inner.lr", "expected a number"),
        ({"inner": {"hidden": [1, "x"]}}, "inner.hidden[1]", "expected an integer"),
    ],
)
def test_bad_values_name_the_field(data, key, words):
    with pytest.raises(ConfigError) as e:
        from_dict(Outer, data, source="p.toml")
    assert e.value.field == key and words in e.value.problem and "p.toml" in str(e.value)


def test_extends_and_overrides(tmp_path):
    (tmp_path / "base.toml").write_text('steps = 5\n[inner]\nlr = 0.1\nhidden = [3]\n')
    (tmp_path / "top.toml").write_text('extends = "base.toml"\n[inner]\nlr = 0.2\n')
    assert read_toml(tmp_path / "top.toml") == {"steps": 5, "inner": {"lr": 0.2, "hidden": [3]}}
    cfg = load_preset(tmp_path / "top.toml", Outer, overrides=["inner.lr=1e-4", "sport=tennis"])
    assert cfg.inner.lr == 1e-4 and cfg.inner.hidden == (3,) and cfg.steps == 5 and cfg.sport == "tennis"


def test_extends_cycle_is_an_error(tmp_path):
    (tmp_path / "a.toml").write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\n')
    with pytest.raises(ConfigError, match="cycle"):
        read_toml(tmp_path / "a.toml")


def test_override_syntax_error():
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        apply_overrides({}, ["nokey"])


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_preset(tmp_path / "nope.toml", Outer)
    (tmp_path / "bad.toml").write_text("steps = = 3")
    with pytest.raises(ConfigError, match="toml"):
        load_preset(tmp_path / "bad.toml", Outer)
