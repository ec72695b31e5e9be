"""Which source joint plays which SMPL joint: shipped maps for known rigs, user maps from TOML.

A joint map names, for SMPL joints (SMPL names such as ``left_hip``; the body names ``L_Hip`` and
the FBX names ``L_Collar`` are accepted too), the source joint whose rotation drives the same
bone. SMPL joints left out keep their rest rotation relative to their parent, which is right for
joints the source lacks (a DeepMimic humanoid has no toes or collars).

A user map (``--joint-map my_rig.toml``)::

    name = "my_rig"          # optional
    units = "cm"             # optional: m, cm, mm, inch, ft, cmu, or metres per unit
    up_axis = "y"            # optional: x, y, z with an optional sign (-z)
    [joints]
    pelvis = "Hips"
    left_hip = "LeftUpLeg"
    ...
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from lma_core.config.loader import read_toml
from lma_core.errors import ConfigError, InputFileError
from lma_core.skeleton import smpl

REQUIRED = ("pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle")
"""Joints every map must name: they fix the scale, the floor and the body's lateral axis."""

UPPER_BODY = ("spine1", "spine2", "spine3", "neck", "head")
"""At least one of these must be mapped: it fixes the body's up axis."""

_ALIASES: dict[str, str] = {}
for _i, _s in enumerate(smpl.SMPL_JOINTS):
    _ALIASES[_s.lower()] = _s
    _ALIASES[smpl.SMPL_FBX_NAMES[_i].lower()] = _s
for _b, _s in zip(smpl.BODY_NAMES, [smpl.SMPL_JOINTS[i] for i in smpl.BODY_TO_SMPL]):
    _ALIASES[_b.lower()] = _s


@dataclass(frozen=True, kw_only=True)
class JointMap:
    """SMPL joint name -> source joint name, plus optional units and up axis of the rig."""

    name: str
    """Name shown in reports and stored in the library metadata."""
    joints: Mapping[str, str]
    """SMPL joint name (SMPL order names) -> source joint name."""
    units: str | float | None = None
    """Metres per unit or a unit name; None = detect from the skeleton's size."""
    up_axis: str | None = None
    """World up axis of the files ('y', '+z', '-y'); None = detect from the motion."""
    description: str = ""
    """What rig this is for."""
    source: str = "built-in"
    """File the map came from (for error messages)."""

    def missing_in(self, joint_names: tuple[str, ...] | list[str]) -> list[str]:
        """Source joints this map names that the given skeleton lacks."""
        have = set(joint_names)
        return [v for v in self.joints.values() if v not in have]

    def check_against(self, joint_names: tuple[str, ...] | list[str], path: str | Path) -> None:
        """Raise InputFileError naming unknown joints (with the closest names the file has)."""
        missing = self.missing_in(joint_names)
        if missing:
            hints = []
            for m in missing[:6]:
                close = difflib.get_close_matches(m, list(joint_names), n=2, cutoff=0.5)
                hints.append(f"{m!r}" + (f" (did you mean {', '.join(map(repr, close))}?)" if close else ""))
            raise InputFileError(path, f"joint map {self.name!r} names joints the file lacks: {', '.join(hints)}")


def _canonical_joint(key: str, source: str) -> str:
    try:
        return _ALIASES[key.lower()]
    except KeyError:
        close = difflib.get_close_matches(key.lower(), list(_ALIASES), n=3)
        raise ConfigError(source, f"joints.{key}", "not an SMPL joint name"
                          + (f"; did you mean {', '.join(close)}?" if close else f"; known: {', '.join(smpl.SMPL_JOINTS)}")) from None


def joint_map_from_dict(d: Mapping[str, Any], source: str = "<dict>") -> JointMap:
    """Build a map from a dict: ``{"joints": {...}, "units": ..., "up_axis": ...}`` or a flat SMPL->source dict."""
    d = dict(d)
    table = d.pop("joints", None)
    meta = {k: d.pop(k) for k in ("name", "units", "up_axis", "description") if k in d}
    if table is None:
        table, d = d, {}
    if d:
        raise ConfigError(source, ", ".join(sorted(d)), "unknown keys (expected name, units, up_axis, description, [joints])")
    if not isinstance(table, Mapping) or not table:
        raise ConfigError(source, "joints", "expected a table of SMPL joint = \"source joint\"")
    joints: dict[str, str] = {}
    for k, v in table.items():
        if not isinstance(v, str) or not v:
            raise ConfigError(source, f"joints.{k}", f"expected a joint name string, found {v!r}")
        canon = _canonical_joint(str(k), source)
        if canon in joints:
            raise ConfigError(source, f"joints.{k}", f"{canon} is mapped twice")
        joints[canon] = v
    missing = [r for r in REQUIRED if r not in joints]
    if missing:
        raise ConfigError(source, "joints", f"must map {', '.join(missing)}")
    if not any(u in joints for u in UPPER_BODY):
        raise ConfigError(source, "joints", f"must map at least one of {', '.join(UPPER_BODY)}")
    units = meta.get("units")
    if units is not None and not isinstance(units, (str, int, float)):
        raise ConfigError(source, "units", f"expected a unit name or metres per unit, found {units!r}")
    up = meta.get("up_axis")
    if up is not None:
        from lma_core.motion.axes import parse_axis

        try:
            parse_axis(up)
        except ValueError as e:
            raise ConfigError(source, "up_axis", str(e)) from None
    return JointMap(name=str(meta.get("name", Path(source).stem)), joints=joints, units=units, up_axis=up,
                    description=str(meta.get("description", "")), source=source)


def load_joint_map(path_or_name: str | Path) -> JointMap:
    """A shipped map by name (``cmu_cgspeed``, ``cc_base``, ...) or a user TOML file."""
    if str(path_or_name) in SHIPPED:
        return SHIPPED[str(path_or_name)]
    p = Path(path_or_name)
    if not p.is_file():
        raise ConfigError(p, "joint map", f"no such file and not a shipped map ({', '.join(SHIPPED)})")
    return joint_map_from_dict(read_toml(p), source=str(p))


def detect_joint_map(joint_names: tuple[str, ...] | list[str], path: str | Path) -> JointMap:
    """The shipped map whose joints the skeleton has (most joints wins), or a clear error."""
    fits = [m for m in SHIPPED.values() if not m.missing_in(joint_names)]
    if not fits:
        shown = ", ".join(list(joint_names)[:40]) + (" ..." if len(joint_names) > 40 else "")
        raise InputFileError(path, f"no shipped joint map fits this skeleton ({len(joint_names)} joints: {shown}); "
                                   "give one with --joint-map FILE.toml ([joints] smpl_name = \"file joint\")")
    return max(fits, key=lambda m: len(m.joints))


def _sided(template: dict[str, str], left: str, right: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for k, v in template.items():
        if "{s}" in k:
            out[k.format(s="left")] = v.format(S=left[0], side=left[1], x=left[2])
            out[k.format(s="right")] = v.format(S=right[0], side=right[1], x=right[2])
        else:
            out[k] = v
    return out


_CGSPEED = _sided({
    "pelvis": "Hips", "{s}_hip": "{side}UpLeg", "{s}_knee": "{side}Leg", "{s}_ankle": "{side}Foot",
    "{s}_foot": "{side}ToeBase", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1",
    "neck": "Neck1", "head": "Head", "{s}_collar": "{side}Shoulder", "{s}_shoulder": "{side}Arm",
    "{s}_elbow": "{side}ForeArm", "{s}_wrist": "{side}Hand", "{s}_hand": "{side}FingerBase",
}, ("L", "Left", "l"), ("R", "Right", "r"))

_CGSPEED_ALT = _sided({
    "pelvis": "Hips", "{s}_hip": "{side}Hip", "{s}_knee": "{side}Knee", "{s}_ankle": "{side}Ankle",
    "{s}_foot": "{side}Toe", "spine1": "lowerback", "spine2": "Chest", "spine3": "Chest2",
    "neck": "Neck", "head": "Head", "{s}_collar": "{side}Collar", "{s}_shoulder": "{side}Shoulder",
    "{s}_elbow": "{side}Elbow", "{s}_wrist": "{side}Wrist", "{s}_hand": "{x}hand",
}, ("L", "Left", "l"), ("R", "Right", "r"))

_CC_BASE = _sided({
    "pelvis": "CC_Base_Hip", "{s}_hip": "CC_Base_{S}_Thigh", "{s}_knee": "CC_Base_{S}_Calf",
    "{s}_ankle": "CC_Base_{S}_Foot", "{s}_foot": "CC_Base_{S}_ToeBase", "spine1": "CC_Base_Waist",
    "spine2": "CC_Base_Spine01", "spine3": "CC_Base_Spine02", "neck": "CC_Base_NeckTwist01",
    "head": "CC_Base_Head", "{s}_collar": "CC_Base_{S}_Clavicle", "{s}_shoulder": "CC_Base_{S}_Upperarm",
    "{s}_elbow": "CC_Base_{S}_Forearm", "{s}_wrist": "CC_Base_{S}_Hand", "{s}_hand": "CC_Base_{S}_Mid1",
}, ("L", "Left", "l"), ("R", "Right", "r"))

_DEEPMIMIC = _sided({
    "pelvis": "root", "spine2": "chest", "neck": "neck", "{s}_hip": "{side}_hip", "{s}_knee": "{side}_knee",
    "{s}_ankle": "{side}_ankle", "{s}_shoulder": "{side}_shoulder", "{s}_elbow": "{side}_elbow",
    "{s}_wrist": "{side}_wrist",
}, ("L", "left", "l"), ("R", "right", "r"))

SHIPPED: dict[str, JointMap] = {
    "cmu_cgspeed": JointMap(name="cmu_cgspeed", joints=_CGSPEED, units="cmu",
                            description="CMU mocap, cgspeed BVH release (Hips, LeftUpLeg, ..., 31 joints, T-pose rest)"),
    "cmu_cgspeed_alt": JointMap(name="cmu_cgspeed_alt", joints=_CGSPEED_ALT, units="cmu",
                                description="CMU mocap, 31-joint variant named LeftHip/LeftKnee/Chest2/LeftCollar (arms-down rest)"),
    "cc_base": JointMap(name="cc_base", joints=_CC_BASE, units="cm",
                        description="Reallusion Character Creator rig (CC_Base_* joints, centimetres, RL_BoneRoot or CC_Base_Hip root)"),
    "deepmimic": JointMap(name="deepmimic", joints=_DEEPMIMIC, units="m", up_axis="+y",
                          description="DeepMimic humanoid3d (15 bodies, Y-up, metres)"),
}
"""Maps shipped with the project, by name."""
