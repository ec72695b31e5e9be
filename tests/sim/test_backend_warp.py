"""The MuJoCo Warp backend against the MuJoCo C backend (the independent reference), on Warp's CPU
device: same scene, same initial states, same ctrl -> same trajectories and contact events.

Tolerances: MJWarp computes in float32, MuJoCo C in float64; float32 rounding (~1e-7 relative)
is amplified by the stiff ball contacts (w0 600-800 rad/s) and by bodies hitting the floor.
Measured worst cases over these horizons: ball position 2e-4 m and velocity 8e-4 m/s after a
racket hit; bodies 3e-5 m, 9e-5 m/s and 3e-4 rad/s over 0.7 s of flailing up to the first
non-foot floor contact (1e-6 m while standing). The bounds leave 5-10x margin. Contact kinds,
their substeps and the non-foot floor flags must match exactly.

Building a Warp backend compiles MJWarp's kernels the first time: ~80 s for the racket scene
and ~35 s more for the humanoid scenes on 2 cores with an empty ``~/.cache/warp``, then 0.5-3 s
per test. So every Warp test is ``slow`` except ``test_ball_on_table_matches_mujoco``, which runs
in the default suite when the kernel cache is already warm (after one ``-m slow`` run) and skips
with that reason when it is cold.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from lma_core.errors import ConfigError
from lma_core.sim.backend import CONTACT_KINDS, PhysicsBackend, WorldState, contact_kind
from lma_core.sim.backend_factory import MirroredBackend, check_backend_device, make_backend
from lma_core.sim.backend_mujoco import MujocoBackend
from lma_core.sim.scene import build_scene
from lma_core.sim.sport import load_sport

POS_TOL, VEL_TOL = 1e-3, 5e-3
BODY_POS_TOL, BODY_VEL_TOL = 2e-4, 3e-3

pytest.importorskip("mujoco_warp")


@pytest.fixture(scope="module")
def preset():
    return load_sport("table_tennis")


@pytest.fixture(scope="module")
def racket_scene(preset):
    return build_scene(preset, num_players=2, players="kinematic_racket", with_ball=True)


@pytest.fixture(scope="module")
def humanoid_scene(preset):
    return build_scene(preset, num_players=1, players="humanoid", with_ball=True)


@pytest.fixture(scope="session")
def warm_warp_cache():
    """Skip unless Warp's kernel cache already holds this backend's and MJWarp's CPU kernels."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    root = Path(wp.config.kernel_cache_dir)
    names = [p.name for p in root.iterdir()] if root.is_dir() else []
    mine = any(n.startswith("wp_lma_core.sim.backend_warp_") for n in names)
    if not mine or len(names) < 60:  # one scene's MJWarp step is ~100 compiled modules
        pytest.skip(f"Warp kernel cache {root} is cold: this test would first spend ~80 s compiling "
                    "(run `pytest -m slow tests/sim/test_backend_warp.py` once to warm it)")


def _warp(scene, n, **cfg):
    from lma_core.sim.backend_warp import WarpBackend, WarpConfig

    return WarpBackend(scene, n, device="cpu", cfg=WarpConfig(**cfg))


def _pair(scene, n):
    return MujocoBackend(scene, n, threads=1), _warp(scene, n)


def _launch(backends, ball_pos, ball_vel):
    """Same ball position/velocity per world in every backend; the rest of the state is copied
    from the first backend (the keyframe at the start), so all start from identical states."""
    ref = backends[0]
    ix = ref.index
    q, v = ref.state().qpos.clone().double(), ref.state().qvel.clone().double()
    q[:, ix.ball_qpos.start:ix.ball_qpos.start + 3] = torch.as_tensor(ball_pos, dtype=torch.float64)
    v[:, ix.ball_qvel.start:ix.ball_qvel.start + 3] = torch.as_tensor(ball_vel, dtype=torch.float64)
    ids = torch.arange(ref.num_worlds)
    for b in backends:
        b.write_state(ids, q, v)


def _err(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.double() - b.double()).abs().max()) if a.numel() else 0.0


def _run_and_compare(cb, wb, steps, ctrl=None):
    """Step both, check every step; return the contact kinds seen and the worst errors."""
    seen = torch.zeros(cb.num_worlds, len(CONTACT_KINDS), dtype=torch.bool)
    worst: dict[str, float] = {}
    for i in range(steps):
        cb.step(ctrl)
        wb.step(ctrl)
        a, b = cb.state(), wb.state()
        assert torch.equal(a.ball_contact, b.ball_contact), f"step {i}: contacts {a.ball_contact} vs {b.ball_contact}"
        assert torch.equal(a.ball_contact_substep, b.ball_contact_substep.to(a.ball_contact_substep.dtype)), f"step {i}"
        assert torch.equal(a.nonfoot_floor_contact, b.nonfoot_floor_contact), f"step {i}"
        assert not b.unstable.any()
        for name, tol in (("ball_pos", POS_TOL), ("ball_vel", VEL_TOL), ("ball_contact_pos", POS_TOL),
                          ("racket_pos", BODY_POS_TOL), ("racket_linvel", BODY_VEL_TOL), ("body_pos", BODY_POS_TOL),
                          ("body_quat", BODY_POS_TOL), ("body_linvel", BODY_VEL_TOL), ("body_angvel", BODY_VEL_TOL),
                          ("time", 1e-5)):
            e = _err(getattr(a, name), getattr(b, name))
            worst[name] = max(worst.get(name, 0.0), e)
            assert e < tol, f"step {i}: {name} differs by {e:.3g} (tolerance {tol})"
        seen |= a.ball_contact
    return seen, worst


# ---- no compilation: argument checks and the CPU mirror -------------------------------------------

def test_backend_device_checks_name_the_problem():
    with pytest.raises(ConfigError, match="expected one of mujoco, warp"):
        check_backend_device("physx", "cpu")
    with pytest.raises(ConfigError, match="cpu, cuda or cuda:<index>"):
        check_backend_device("warp", "tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="sees no CUDA GPU"):
            check_backend_device("warp", "cuda")


def test_make_backend_mujoco_is_the_c_backend(racket_scene):
    be = make_backend(racket_scene, 3, backend="mujoco", device="cpu", seed=1)
    assert isinstance(be, MujocoBackend) and isinstance(be, PhysicsBackend)
    assert be.num_worlds == 3 and be.state().qpos.shape == (3, racket_scene.model.nq)


def test_mirror_copies_every_field_as_float32(racket_scene):
    inner = MujocoBackend(racket_scene, 2, threads=1)
    mirror = MirroredBackend(inner, "cpu")
    st = mirror.state()
    _launch([mirror], [[-0.5, 0.0, 1.0], [0.3, 0.1, 1.0]], [[1.0, 0.0, -1.0]] * 2)
    bounced = torch.zeros(2, dtype=torch.bool)
    for _ in range(8):
        mirror.step(None)
        bounced |= st.ball_contact[:, contact_kind("surface")]
    src = inner.state()
    assert mirror.state() is st and st.qpos.dtype == torch.float32 and st.ball_contact.dtype == torch.bool
    assert bounced.all(), "the balls must have bounced on the table"
    for name in WorldState.__dataclass_fields__:
        assert _err(getattr(src, name), getattr(st, name)) < 1e-6, name


# ---- equivalence with MuJoCo C (compiles MJWarp: slow) -----------------------------------------

def test_ball_on_table_matches_mujoco(racket_scene, warm_warp_cache):
    cb, wb = _pair(racket_scene, 3)
    assert isinstance(wb, PhysicsBackend) and wb.state().qpos.dtype == torch.float32
    # three drops: straight down, rolling forward, fast and flat (refined pieces near the table)
    _launch([cb, wb], [[-0.5, 0.0, 1.1], [-0.3, 0.2, 1.0], [-1.0, -0.3, 0.95]],
            [[0.0, 0.0, -1.0], [1.0, 0.0, -1.0], [4.0, 0.5, -2.0]])
    seen, worst = _run_and_compare(cb, wb, 24)
    assert seen[:, contact_kind("surface")].all(), f"every ball must bounce on the table: {seen}"


@pytest.mark.slow
def test_racket_hit_matches_mujoco(racket_scene):
    cb, wb = _pair(racket_scene, 2)
    rp = cb.state().racket_pos[0, 0].double()
    _launch([cb, wb], torch.stack([rp + torch.tensor([0.4, 0.0, 0.0]), rp + torch.tensor([0.3, 0.02, 0.03])]),
            [[-4.0, 0.0, 0.5], [-8.0, 0.0, 0.0]])
    seen, _ = _run_and_compare(cb, wb, 3)
    assert seen[:, contact_kind("racket_0")].all(), f"both balls must hit racket 0: {seen}"
    assert (wb.state().ball_vel[:, 0] > 0).all(), "after the hit the balls fly back toward +x"
    _run_and_compare(cb, wb, 8)


@pytest.mark.slow
def test_graph_replay_equals_eager_launches(racket_scene):
    g, e = _warp(racket_scene, 2, graph=True), _warp(racket_scene, 2, graph=False)
    _launch([g, e], [[-0.5, 0.0, 1.0], [-1.0, 0.1, 0.9]], [[1.0, 0.0, -1.0], [4.0, 0.0, -2.0]])
    for _ in range(12):
        g.step(None)
        e.step(None)
    for name in WorldState.__dataclass_fields__:
        assert torch.equal(getattr(g.state(), name), getattr(e.state(), name)), name


@pytest.mark.slow
def test_reset_write_and_unstable_worlds_match_mujoco(racket_scene):
    cb, wb = _pair(racket_scene, 3)
    _launch([cb, wb], [[-0.5, 0.0, 1.1]] * 3, [[1.0, 0.0, -1.0]] * 3)
    for _ in range(5):
        cb.step(None)
        wb.step(None)
    # world 1: back to the keyframe; world 2: a NaN velocity (must be flagged and frozen)
    cb.reset_worlds(torch.tensor([1]))
    wb.reset_worlds(torch.tensor([1]))
    assert float(wb.state().time[1]) == 0.0 and float(wb.state().time[0]) > 0.1
    key = torch.as_tensor(racket_scene.model.key_qpos[0], dtype=torch.float32)
    assert _err(wb.state().qpos[1], key) < 1e-7
    q, v = cb.state().qpos[2:3].clone(), cb.state().qvel[2:3].clone()
    v[0, 0] = float("nan")
    cb.write_state(torch.tensor([2]), q, v)
    wb.write_state(torch.tensor([2]), q, v)
    frozen = wb.state().qpos[2].clone()
    for _ in range(6):
        cb.step(None)
        wb.step(None)
        assert torch.equal(cb.state().unstable, wb.state().unstable)
        a, b = cb.state(), wb.state()
        for w in (0, 1):
            assert _err(a.qpos[w], b.qpos[w]) < POS_TOL and _err(a.ball_vel[w], b.ball_vel[w]) < VEL_TOL
    assert wb.state().unstable.tolist() == [False, False, True]
    assert torch.equal(wb.state().qpos[2], frozen), "an unstable world is not stepped"
    wb.reset_worlds(torch.tensor([2]))
    assert not wb.state().unstable.any()
    with pytest.raises(Exception, match=r"world ids must be in \[0, 3\)"):
        wb.reset_worlds(torch.tensor([3]))


@pytest.mark.slow
def test_humanoid_feet_fall_and_racket_match_mujoco(humanoid_scene):
    cb, wb = _pair(humanoid_scene, 2)
    rp = cb.state().racket_pos[0, 0].double()
    # world 0: a ball falls on the racket face (rest pose: arms out, face horizontal), 7.5 cm off
    # its centre so it misses the hand box around the centre; world 1: a ball bouncing on the table
    _launch([cb, wb], torch.stack([rp + torch.tensor([0.075, 0.0, 0.25]), torch.tensor([-0.5, 0.0, 1.1])]),
            [[0.0, 0.0, -2.0], [1.0, 0.0, -1.0]])
    n = humanoid_scene.index.actuators_per_player
    stand = torch.zeros(2, 1, n)
    seen, _ = _run_and_compare(cb, wb, 12, stand)
    assert seen[0, contact_kind("racket_0")] and seen[1, contact_kind("surface")], seen
    # PD targets far from the pose: the humanoids collapse. Compared up to the first control step
    # in which a non-foot body touches the floor (that step included): the impacts that follow
    # amplify float32 rounding chaotically (measured: body error 3e-5 m before, 1e-3 m after).
    # The balls go 50 m up first: a ball bouncing beside a flailing humanoid shares its world's
    # constraint solve, whose float32 convergence limits the rebound to ~0.3 % (1.4e-2 m/s at
    # 5.4 m/s), beyond the tolerance used here.
    _launch([cb, wb], [[-1.0, 0.0, 50.0], [1.0, 0.0, 50.0]], [[0.0, 0.0, 0.0]] * 2)
    flail = 0.6 * torch.randn(2, 1, n, generator=torch.Generator().manual_seed(0))
    for _ in range(45):
        _run_and_compare(cb, wb, 1, flail)
        if cb.state().nonfoot_floor_contact.any():
            break
    assert cb.state().nonfoot_floor_contact.any(), "the flailing humanoids must touch the floor with a non-foot body"


@pytest.mark.slow
def test_fast_ball_past_a_hand_matches_mujoco(humanoid_scene):
    """Near body parts the ball's steps are split too (nothing else is near the left hand)."""
    from lma_core.skeleton.smpl import BODY_NAMES

    cb, wb = _pair(humanoid_scene, 2)
    hand = cb.state().body_pos[0, 0, BODY_NAMES.index("L_Hand")].double()
    _launch([cb, wb], torch.stack([hand + torch.tensor([0.6, 0.0, 0.0]), hand + torch.tensor([0.6, 0.0, 0.12])]),
            [[-15.0, 0.0, 0.0], [-15.0, 0.0, 0.0]])
    n = humanoid_scene.index.actuators_per_player
    seen, _ = _run_and_compare(cb, wb, 3, torch.zeros(2, 1, n))
    assert seen[0, contact_kind("body_0")] and not seen[1].any(), f"world 0 hits the hand, world 1 passes: {seen}"


@pytest.mark.slow
def test_make_backend_warp_cpu(racket_scene):
    from lma_core.sim.backend_warp import WarpBackend

    be = make_backend(racket_scene, 2, backend="warp", device="cpu", seed=0)
    assert isinstance(be, WarpBackend) and be.device == torch.device("cpu")
    with pytest.raises(Exception, match="ctrl must be None"):
        be.step(torch.zeros(2, 2, 3))


# ---- the GPU check script's paths that a CPU can run --------------------------------------------

def _gpu_check(tmp_path, *args):
    import json
    import subprocess
    import sys

    from lma_core.sim.gpu_check import REPO

    p = subprocess.run([sys.executable, "-m", "lma_core.sim.gpu_check", "--out", str(tmp_path), *args], cwd=REPO,
                       capture_output=True, text=True, timeout=900)
    return p.returncode, json.loads((tmp_path / "gpu_check.json").read_text()), p


def test_gpu_check_respects_its_budget(tmp_path):
    lib = tmp_path / "lib.npz"  # only its existence is checked before the budget cuts the run
    lib.write_bytes(b"")
    rc, doc, _ = _gpu_check(tmp_path, "--device", "cpu", "--worlds", "4", "--budget-s", "1", "--motion-lib", str(lib))
    assert rc == 0 and doc["ok"] and doc["elapsed_s"] < 60
    assert doc["env"]["torch"] and doc["env"]["mujoco_warp"]
    assert all(r.get("skipped") == "budget" for r in doc["cpu_backend"] + doc["warp"] + doc["raw_mjwarp"])
    assert "budget" in doc["train"]["skipped"] or "flags" in doc["train"]["skipped"]


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the message of a machine without CUDA")
def test_gpu_check_without_cuda_fails_with_a_json_error(tmp_path):
    rc, doc, p = _gpu_check(tmp_path, "--device", "cuda", "--worlds", "4", "--quick", "--budget-s", "20")
    assert rc == 1 and not doc["ok"] and "Traceback" not in p.stdout
    assert any("has no CUDA" in e["error"] for e in doc["errors"]), doc["errors"]
    assert doc["warp"] == [] and "device not usable" in doc["train"]["skipped"]


@pytest.mark.slow
def test_gpu_check_cpu_dry_run_end_to_end(tmp_path):
    """The command a GPU machine runs, on Warp's CPU device with 4 worlds (CI: ~2-4 min)."""
    rc, doc, p = _gpu_check(tmp_path, "--device", "cpu", "--worlds", "4", "--quick")
    assert rc == 0 and doc["ok"], (doc["errors"], p.stderr[-2000:])
    measured = [r for r in doc["warp"] if "env_steps_per_s" in r]
    assert {(r["ball"], tuple(r["overrides"])) for r in measured} == {(True, ()), (False, ()), (True, ("physics.ball_refine_max=1",))}
    assert all(r["env_steps_per_s"] > 0 and r["unstable_worlds"] == 0 for r in measured)
    assert doc["cpu_backend"][0]["control_steps_per_s"] > 0 and doc["raw_mjwarp"][0]["physics_steps_per_s"] > 0
    train = doc["train"]
    if "skipped" not in train:
        assert train["checkpoints"] and train["metrics_last"], train
        assert train["backend_flags"] and "--backend warp --device cpu" in train["command"], train
        assert train["train_env_steps_per_s_median"] > 0 and train["env_steps_logged"] > 0, train


def test_cuda_device_follows_torchrun_local_rank(monkeypatch):
    from lma_core.sim.backend_factory import resolve_device

    monkeypatch.delenv("LOCAL_RANK", raising=False)
    assert resolve_device("cuda") == "cuda" and resolve_device("cpu") == "cpu"
    monkeypatch.setenv("LOCAL_RANK", "3")
    assert resolve_device("cuda") == "cuda:3" and resolve_device("cuda:1") == "cuda:1" and resolve_device("cpu") == "cpu"
