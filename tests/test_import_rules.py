"""The one-way flow, enforced: walk the sources with ast and fail on a forbidden import edge."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# package -> modules it must never import (prefix match on the dotted name)
FORBIDDEN = {
    "lma_core": ("bpy", "blender_addon", "render"),
    "lma_core.skeleton": ("lma_core.sim", "lma_core.train", "lma_core.rally", "lma_core.export", "torch.distributed"),
    "lma_core.sim": ("lma_core.train", "lma_core.rally", "lma_core.export", "lma_core.models"),
    "lma_core.motion": ("lma_core.train", "lma_core.rally", "lma_core.export"),
    "lma_core.models": ("lma_core.train", "lma_core.rally", "lma_core.export"),
    "lma_core.train": ("lma_core.rally", "lma_core.export"),
    "lma_core.export": ("lma_core.train", "lma_core.models"),
    "blender_addon": ("torch", "mujoco", "lma_core"),
    "render": ("torch", "mujoco", "lma_core.train", "lma_core.models", "lma_core.sim"),
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
    return found


def _violations() -> list[str]:
    bad = []
    for top in ("lma_core", "blender_addon", "render"):
        for path in sorted((ROOT / top).rglob("*.py")):
            mod = _module_name(path)
            rules = [v for k, v in FORBIDDEN.items() if mod == k or mod.startswith(k + ".")]
            for lineno, name in _imports(path):
                for banned in (b for r in rules for b in r):
                    if name == banned or name.startswith(banned + "."):
                        bad.append(f"{path.relative_to(ROOT)}:{lineno}: {mod} imports {name}")
    return bad


def test_no_forbidden_import_edges():
    assert _violations() == []


def test_checker_catches_a_forbidden_edge(tmp_path, monkeypatch):
    fake = tmp_path / "lma_core" / "export"
    fake.mkdir(parents=True)
    (fake / "leak.py").write_text("import bpy\nfrom lma_core.train import ppo\n")
    monkeypatch.setattr("tests.test_import_rules.ROOT", tmp_path)
    for d in ("blender_addon", "render"):
        (tmp_path / d).mkdir()
    found = _violations()
    assert any("imports bpy" in f for f in found)
    assert any("imports lma_core.train" in f for f in found)
