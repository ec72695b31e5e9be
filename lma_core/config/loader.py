"""TOML presets -> typed, frozen dataclasses.

Why hand-rolled and small: the rules we need are few and strict (unknown keys rejected, types
checked, nested tables become nested dataclasses, `a.b.c=value` overrides applied last, the
resolved config written beside every output), and pydantic is not otherwise in the stack.

A preset may start with ``extends = "other.toml"`` (relative to itself): the other file is
loaded first and this one's tables override it key by key, so variants stay small.

Usage::

    @dataclass(frozen=True, kw_only=True)
    class PPOConfig:
        lr: float = 2e-5
        \"\"\"Adam learning rate.\"\"\"

    cfg = load_preset("presets/train/tracker_cpu.toml", TrackerConfig, overrides=["ppo.lr=1e-4"])
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

from lma_core.atomic import write_bytes_atomic
from lma_core.errors import ConfigError

T = TypeVar("T")

PRESETS_DIR = Path(__file__).resolve().parents[2] / "presets"
"""The presets shipped with the project (repository root / presets)."""


def resolve_preset_path(name_or_path: str | Path) -> Path:
    """A path as given if it exists, else a file under presets/ (``.toml`` may be omitted)."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    for cand in (PRESETS_DIR / p, PRESETS_DIR / f"{p}.toml"):
        if cand.is_file():
            return cand
    known = sorted(str(q.relative_to(PRESETS_DIR)) for q in PRESETS_DIR.rglob("*.toml"))
    raise ConfigError(name_or_path, "preset", f"no such file; shipped presets: {', '.join(known)}")


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, following ``extends`` chains (cycles are an error)."""
    return _read_toml(Path(path), ())


def _read_toml(path: Path, seen: tuple[Path, ...]) -> dict[str, Any]:
    path = path.resolve()
    if path in seen:
        raise ConfigError(path, "extends", "cycle: " + " -> ".join(str(s) for s in (*seen, path)))
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(path, "file", "not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(path, "toml", str(e)) from None
    base_name = data.pop("extends", None)
    if base_name is None:
        return data
    if not isinstance(base_name, str):
        raise ConfigError(path, "extends", f"expected a file name, found {base_name!r}")
    base = _read_toml(path.parent / base_name, (*seen, path))
    return deep_merge(base, data)


def deep_merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    """Tables merge recursively; any other value in ``top`` replaces the one in ``base``."""
    out = dict(base)
    for k, v in top.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def apply_overrides(data: dict[str, Any], overrides: list[str], source: str = "override") -> dict[str, Any]:
    """Apply ``a.b.c=value`` strings; the value is parsed as TOML (so 1e-4, true, [1,2], "s")."""
    out = json.loads(json.dumps(data))  # deep copy of plain data
    for item in overrides:
        if "=" not in item:
            raise ConfigError(source, item, "expected KEY=VALUE (e.g. ppo.lr=1e-4)")
        key, raw = (s.strip() for s in item.split("=", 1))
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw  # bare words are strings: sport=tennis
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(source, key, f"{part!r} is not a table")
        node[parts[-1]] = value
    return out


def from_dict(cls: type[T], data: dict[str, Any], source: str | Path = "<dict>", prefix: str = "") -> T:
    """Build dataclass ``cls`` from plain data, rejecting unknown keys and wrong types."""
    if not isinstance(data, dict):
        raise ConfigError(source, prefix or cls.__name__, f"expected a table, found {type(data).__name__}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(source, prefix + unknown[0], f"unknown key; known keys: {', '.join(sorted(fields))}")
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _coerce(hints[name], value, source, f"{prefix}{name}")
    try:
        return cls(**kwargs)
    except TypeError as e:  # a required field is missing
        raise ConfigError(source, prefix or cls.__name__, str(e)) from None
    except ValueError as e:  # __post_init__ range checks
        raise ConfigError(source, prefix or cls.__name__, str(e)) from None


def _coerce(tp: Any, value: Any, source: str | Path, key: str) -> Any:
    origin = get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, source, key + ".")
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(source, key, f"expected one of {list(get_args(tp))}, found {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(a, value, source, key)
            except ConfigError as e:
                errors.append(e.problem)
        raise ConfigError(source, key, "; ".join(errors))
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, key, f"expected an array, found {value!r}")
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(source, key, f"expected {len(args)} values, found {len(value)}")
            return tuple(_coerce(a, v, source, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
        elem = args[0] if args else Any
        items = [_coerce(elem, v, source, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(source, key, f"expected a table, found {value!r}")
        _, vt = get_args(tp) or (str, Any)
        return {k: _coerce(vt, v, source, f"{key}.{k}") for k, v in value.items()}
    if tp is Any:
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, key, f"expected a number, found {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"expected an integer, found {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected true or false, found {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"expected a string, found {value!r}")
        return value
    raise ConfigError(source, key, f"unsupported field type {tp!r}")


def load_preset(path_or_name: str | Path, cls: type[T], overrides: list[str] | None = None) -> T:
    """Read a preset (following ``extends``), apply overrides, validate into ``cls``."""
    path = resolve_preset_path(path_or_name)
    data = apply_overrides(read_toml(path), overrides or [], source=str(path))
    return from_dict(cls, data, source=path)


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain-data form of a config dataclass (tuples become lists), for JSON/TOML dumps."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def dump_resolved(cfg: Any, path: str | Path) -> Path:
    """Write the resolved config as JSON beside an output, so every result says how it was made."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(path, (json.dumps(to_dict(cfg), indent=2, sort_keys=True) + "\n").encode("utf-8"))
    return path
