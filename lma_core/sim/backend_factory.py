"""One call that every trainer, rally generator and benchmark uses to get physics:
``make_backend(scene, num_worlds, backend, device, seed)``, behind the ``--backend mujoco|warp``
and ``--device cpu|cuda`` flags.

- ``mujoco``: MuJoCo C on a CPU thread pool (:mod:`lma_core.sim.backend_mujoco`), float64 state
  on the CPU. With ``device="cuda"`` the physics still runs on the CPU and the state is mirrored
  to the GPU (float32) after every call, for networks that train there.
- ``warp``: MuJoCo Warp (:mod:`lma_core.sim.backend_warp`), float32 state on ``device``:
  ``cuda`` / ``cuda:<i>`` for training, ``cpu`` (Warp's CPU device, slow) for tests.

Both take the same compiled scene and give the same ``WorldState`` fields; code reading the
state should not assume its dtype (``.float()`` where it matters).
"""

from __future__ import annotations

import dataclasses
import os
from typing import Literal

import torch

from lma_core.errors import ConfigError
from lma_core.sim.backend import PhysicsBackend, WorldState
from lma_core.sim.scene import Scene

BACKENDS = ("mujoco", "warp")
"""Values of every command's ``--backend`` flag."""
DEVICES = ("cpu", "cuda")
"""Values of ``--device`` (``cuda:<i>`` also accepted: one process per GPU)."""
BackendName = Literal["mujoco", "warp"]


def check_backend_device(backend: str, device: str) -> None:
    """Reject impossible ``--backend`` / ``--device`` combinations before anything is built."""
    if backend not in BACKENDS:
        raise ConfigError("--backend", "backend", f"expected one of {', '.join(BACKENDS)}, found {backend!r}")
    kind = str(device).split(":", 1)[0]
    if kind not in DEVICES:
        raise ConfigError("--device", "device", f"expected cpu, cuda or cuda:<index>, found {device!r}")
    if kind == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError("--device", "device", f"{device!r} asked for, but torch {torch.__version__} "
                              "sees no CUDA GPU (CPU-only build or no driver; README: GPU training)")


def resolve_device(device: str) -> str:
    """``cuda`` -> ``cuda:<LOCAL_RANK>`` under ``torchrun`` (one process per GPU), else unchanged.

    Ray and ``CUDA_VISIBLE_DEVICES`` need nothing: each process then sees its GPU as ``cuda:0``.
    """
    rank = os.environ.get("LOCAL_RANK")
    return f"cuda:{int(rank)}" if device == "cuda" and rank is not None else device


def make_backend(scene: Scene, num_worlds: int, backend: str = "mujoco", device: str = "cpu",
                 seed: int | None = None, threads: int | None = None) -> PhysicsBackend:
    """``num_worlds`` worlds of ``scene`` on the chosen physics backend and device.

    ``seed`` is accepted so every trainer makes one uniform call; both physics backends are
    deterministic (same state + ctrl -> same next state), so it changes nothing here; the
    environments seed their own generators. ``threads`` sizes MuJoCo C's thread pool (default:
    torch's thread count) and is ignored by Warp. ``device="cuda"`` picks ``cuda:$LOCAL_RANK``
    when run under ``torchrun``.
    """
    del seed
    device = resolve_device(device)
    check_backend_device(backend, device)
    if backend == "mujoco":
        from lma_core.sim.backend_mujoco import MujocoBackend

        cpu = MujocoBackend(scene, num_worlds, threads=threads)
        return cpu if str(device) == "cpu" else MirroredBackend(cpu, device)
    try:
        from lma_core.sim.backend_warp import WarpBackend
    except ImportError as e:
        raise ConfigError("--backend", "backend", f"'warp' needs mujoco-warp and warp-lang "
                          f"(pip install -e '.[gpu]'): {e}") from None
    return WarpBackend(scene, num_worlds, device=device)


class MirroredBackend:
    """A CPU backend whose state is copied to another device after every step/write/reset.

    For MuJoCo C physics with networks on a GPU: ctrl comes back to the CPU, the state goes out
    (floats as float32) into preallocated tensors, so the ``WorldState`` object stays the same.
    """

    def __init__(self, inner: PhysicsBackend, device: str | torch.device):
        self.inner = inner
        self.device = torch.device(device)
        self.num_worlds, self.num_players, self.index = inner.num_worlds, inner.num_players, inner.index
        src = inner.state()
        self._state = WorldState(**{
            f.name: torch.empty_like(getattr(src, f.name), device=self.device,
                                     dtype=torch.float32 if getattr(src, f.name).is_floating_point() else None)
            for f in dataclasses.fields(WorldState)
        })
        self._sync()

    def _sync(self) -> None:
        src = self.inner.state()
        for f in dataclasses.fields(WorldState):
            getattr(self._state, f.name).copy_(getattr(src, f.name), non_blocking=True)

    def step(self, ctrl: torch.Tensor | None) -> None:
        """Step the CPU physics with ``ctrl`` (any device), then mirror the state."""
        self.inner.step(None if ctrl is None else ctrl.detach().to("cpu"))
        self._sync()

    def state(self) -> WorldState:
        """The mirrored state (same object every call, updated in place)."""
        return self._state

    def write_state(self, world_ids, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        """``write_state`` on the CPU backend, then mirror."""
        self.inner.write_state(torch.as_tensor(world_ids).cpu(), qpos.detach().cpu(), qvel.detach().cpu())
        self._sync()

    def reset_worlds(self, world_ids) -> None:
        """``reset_worlds`` on the CPU backend, then mirror."""
        self.inner.reset_worlds(torch.as_tensor(world_ids).cpu())
        self._sync()

    def close(self) -> None:
        """Close the CPU backend (its thread pool)."""
        close = getattr(self.inner, "close", None)
        if close is not None:
            close()
