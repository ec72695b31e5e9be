"""BVH reader: any hierarchy, any channel order per joint, into a :class:`SourceMotion`.

The format in one paragraph: a HIERARCHY of ``ROOT``/``JOINT`` blocks, each with an ``OFFSET``
(translation from the parent, in the parent's frame) and ``CHANNELS n name...``; leaves may hold an
``End Site`` with an offset. MOTION then gives ``Frames:``, ``Frame Time:`` and one line of
numbers per frame, the channels of every joint in hierarchy order. Rotation channels are degrees;
a joint's local rotation is the product of its rotation channels in the order listed
(``Zrotation Yrotation Xrotation`` -> Rz Ry Rx). Position channels add to the offset.

Nothing here guesses units or up axis: BVH fixes neither, so the retargeter detects both.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from lma_core.errors import InputFileError
from lma_core.motion.clip import snap_fps
from lma_core.motion.source import MAX_FPS, MIN_FPS, SourceMotion, check_finite

MAX_JOINTS = 2000
"""More joints than this is not a character rig: refuse instead of allocating huge arrays."""

MAX_ABS_VALUE = 1e7
"""No channel of a real clip (degrees, or positions in any unit) comes near this."""

MAX_VALUES = 200_000_000
"""Upper bound on frames x channels read from one file (about 1.6 GB of float64)."""

_ROT_CHANNELS = {"xrotation": 0, "yrotation": 1, "zrotation": 2}
_POS_CHANNELS = {"xposition": 0, "yposition": 1, "zposition": 2}


class _Tokens:
    """Whitespace tokens of the hierarchy with a cursor and errors that say what was expected."""

    def __init__(self, text: str, path: Path):
        self.toks = text.replace("{", " { ").replace("}", " } ").split()
        self.i = 0
        self.path = path

    def next(self, what: str) -> str:
        if self.i >= len(self.toks):
            raise InputFileError(self.path, f"hierarchy ends early: expected {what}")
        t = self.toks[self.i]
        self.i += 1
        return t

    def peek(self) -> str | None:
        return self.toks[self.i] if self.i < len(self.toks) else None

    def expect(self, word: str) -> None:
        t = self.next(repr(word))
        if t.lower() != word.lower():
            raise InputFileError(self.path, f"hierarchy: expected {word!r}, found {t!r}")

    def number(self, what: str) -> float:
        t = self.next(what)
        try:
            v = float(t)
        except ValueError:
            raise InputFileError(self.path, f"hierarchy: expected a number for {what}, found {t!r}") from None
        if not np.isfinite(v) or abs(v) > MAX_ABS_VALUE:
            raise InputFileError(self.path, f"hierarchy: {what} is {t}")
        return v


def read_bvh(path: str | Path) -> SourceMotion:
    """Parse a BVH file; raise :class:`InputFileError` (file + problem) for anything malformed."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise InputFileError(path, f"cannot read: {e.strerror or e}") from None
    text = raw.decode("utf-8", errors="replace")
    m = re.search(r"^\s*MOTION\s*$", text, flags=re.MULTILINE)
    if not text.lstrip().upper().startswith("HIERARCHY"):
        raise InputFileError(path, "not a BVH file: it must start with HIERARCHY")
    if m is None:
        raise InputFileError(path, "no MOTION section (file truncated?)")
    names, parents, offsets, channels, end_sites = _parse_hierarchy(text[: m.start()], path)
    values, fps = _parse_motion(text[m.end():], sum(len(c) for c in channels), path)
    local_rot, local_pos = _channels_to_transforms(values, offsets, channels)
    return SourceMotion(
        name=path.stem, path=str(path), fmt="bvh", joint_names=tuple(names), parents=tuple(parents),
        offsets=np.asarray(offsets, dtype=np.float64).reshape(-1, 3), local_rot=local_rot,
        local_pos=local_pos, fps=fps, end_sites=end_sites,
    )


def _parse_hierarchy(text: str, path: Path):
    tk = _Tokens(text, path)
    tk.expect("HIERARCHY")
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    end_sites: dict[int, np.ndarray] = {}
    stack: list[int] = []  # open joint blocks; -2 marks an End Site block
    seen_root = False
    while (t := tk.peek()) is not None:
        kw = tk.next("keyword").upper()
        if kw in ("ROOT", "JOINT"):
            if kw == "ROOT" and seen_root and stack:
                raise InputFileError(path, "hierarchy: ROOT inside another joint")
            if kw == "JOINT" and not stack:
                raise InputFileError(path, "hierarchy: JOINT outside any ROOT")
            seen_root = True
            name = tk.next("joint name")
            if name in ("{", "}"):
                raise InputFileError(path, f"hierarchy: {kw} without a name")
            if name in names:
                raise InputFileError(path, f"hierarchy: joint name {name!r} used twice")
            if len(names) >= MAX_JOINTS:
                raise InputFileError(path, f"hierarchy has more than {MAX_JOINTS} joints")
            if stack and stack[-1] == -2:
                raise InputFileError(path, f"hierarchy: joint {name!r} inside an End Site")
            parents.append(stack[-1] if stack else -1)
            names.append(name)
            tk.expect("{")
            tk.expect("OFFSET")
            offsets.append([tk.number(f"OFFSET of {name}") for _ in range(3)])
            tk.expect("CHANNELS")
            n = tk.number(f"channel count of {name}")
            if n != int(n) or not 0 <= n <= 9:
                raise InputFileError(path, f"hierarchy: joint {name!r} declares {n:g} channels")
            chans = [tk.next(f"channel of {name}").lower() for _ in range(int(n))]
            bad = [c for c in chans if c not in _ROT_CHANNELS and c not in _POS_CHANNELS]
            if bad or len(set(chans)) != len(chans):
                raise InputFileError(path, f"hierarchy: joint {name!r} has bad channels {chans}")
            channels.append(chans)
            stack.append(len(names) - 1)
        elif kw == "END":
            tk.expect("Site")
            if not stack or stack[-1] < 0:
                raise InputFileError(path, "hierarchy: End Site outside a joint")
            owner = stack[-1]
            tk.expect("{")
            tk.expect("OFFSET")
            end_sites[owner] = np.array([tk.number("End Site OFFSET") for _ in range(3)])
            stack.append(-2)
        elif kw == "}":
            if not stack:
                raise InputFileError(path, "hierarchy: unbalanced '}'")
            stack.pop()
        else:
            raise InputFileError(path, f"hierarchy: unexpected token {kw!r}")
    if stack:
        raise InputFileError(path, "hierarchy: a joint block is not closed (missing '}')")
    if not names:
        raise InputFileError(path, "hierarchy has no joints")
    return names, parents, offsets, channels, end_sites


def _parse_motion(text: str, n_channels: int, path: Path) -> tuple[np.ndarray, float]:
    m = re.match(r"\s*Frames\s*:\s*(\S+)\s+Frame\s+Time\s*:\s*(\S+)", text, flags=re.IGNORECASE)
    if m is None:
        raise InputFileError(path, "MOTION section lacks 'Frames:' and 'Frame Time:' lines")
    try:
        n_frames = int(m.group(1))
        frame_time = float(m.group(2))
    except ValueError:
        raise InputFileError(path, f"bad MOTION header: Frames {m.group(1)!r}, Frame Time {m.group(2)!r}") from None
    if n_frames <= 0:
        raise InputFileError(path, f"clip has {n_frames} frames (zero-length clip)")
    if not np.isfinite(frame_time) or frame_time <= 0 or not (MIN_FPS <= 1.0 / frame_time <= MAX_FPS):
        raise InputFileError(path, f"absurd Frame Time {m.group(2)} s (frame rate must be {MIN_FPS:g}-{MAX_FPS:g} fps)")
    if n_frames * max(n_channels, 1) > MAX_VALUES:
        raise InputFileError(path, f"{n_frames} frames x {n_channels} channels is too large to read")
    toks = text[m.end():].split()
    want = n_frames * n_channels
    if len(toks) < want:
        raise InputFileError(path, f"declares {n_frames} frames of {n_channels} channels but holds only "
                                   f"{len(toks) // max(n_channels, 1)} complete frames (file truncated?)")
    if len(toks) > want:
        raise InputFileError(path, f"holds {len(toks)} values after the header, expected {n_frames} x {n_channels}")
    try:
        values = np.array(toks, dtype=np.float64).reshape(n_frames, n_channels)
    except ValueError:
        bad = next(t for t in toks if not _is_float(t))
        raise InputFileError(path, f"MOTION data holds a non-number {bad[:40]!r}") from None
    check_finite(path, "MOTION data (frame, channel)", values)
    if values.size and np.abs(values).max() > MAX_ABS_VALUE:
        f, c = np.unravel_index(int(np.abs(values).argmax()), values.shape)
        raise InputFileError(path, f"absurd value {values[f, c]:g} in MOTION data (frame {f}, channel {c})")
    return values, snap_fps(1.0 / frame_time)


def _is_float(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def _axis_rotations(angles_deg: np.ndarray, axis: int) -> np.ndarray:
    """(F,) degrees -> (F, 3, 3) rotation matrices about one coordinate axis."""
    a = np.deg2rad(angles_deg)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros((len(a), 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[:, axis, axis] = 1.0
    m[:, i, i] = c
    m[:, j, j] = c
    m[:, i, j] = -s
    m[:, j, i] = s
    return m


def _channels_to_transforms(values: np.ndarray, offsets, channels) -> tuple[np.ndarray, np.ndarray]:
    n_frames, n_joints = values.shape[0], len(channels)
    local_rot = np.broadcast_to(np.eye(3), (n_frames, n_joints, 3, 3)).copy()
    local_pos = np.broadcast_to(np.asarray(offsets, dtype=np.float64), (n_frames, n_joints, 3)).copy()
    col = 0
    for j, chans in enumerate(channels):
        for c in chans:
            v = values[:, col]
            col += 1
            if c in _POS_CHANNELS:
                local_pos[:, j, _POS_CHANNELS[c]] += v
            else:
                local_rot[:, j] = local_rot[:, j] @ _axis_rotations(v, _ROT_CHANNELS[c])
    return local_rot, local_pos
