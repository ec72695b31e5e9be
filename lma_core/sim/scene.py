"""Sport scenes from presets: table or court, net, floor, ball, and 0-2 players (humanoids or
free-floating scripted rackets), with contact filtering and an index of every address the
environment needs.

World: origin at the table/court centre, net at x = 0, Z-up. Player 0 stands at x < 0 facing
+x, player 1 at x > 0 facing -x. Only meaningful pairs collide (``contact_filter = "sport"``):
body geoms vs the floor/court (contype/conaffinity), and the ball vs surface, net, floor,
rackets and every body geom (explicit ``<pair>`` elements, each with its own solref tuned to
the rebound rules). Body-body self collisions are off.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np

from lma_core.errors import ConfigError
from lma_core.sim.config import ContactConfig, PhysicsConfig, SceneConfig
from lma_core.sim.constants import CONTACT_KINDS, NUM_ACTUATORS

RACKET_HAND = "R_Hand"
"""The body that holds the racket (the racket is its child body)."""
from lma_core.sim.humanoid import Collision, HumanoidNames, add_humanoid, add_racket_geoms
from lma_core.sim.sport import SportPreset

PlayerKind = Literal["humanoid", "kinematic_racket"]

_INTEGRATOR = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}
_SOLVER = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG, "pgs": mujoco.mjtSolver.mjSOL_PGS}
_CONE = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}

# PHC's exclusions, only used when every pair collides (contact_filter = "all")
_PHC_EXCLUDES = (
    ("Torso", "Chest"), ("Head", "Chest"), ("R_Knee", "R_Toe"), ("R_Knee", "L_Ankle"), ("R_Knee", "L_Toe"),
    ("L_Knee", "L_Toe"), ("L_Knee", "R_Ankle"), ("L_Knee", "R_Toe"), ("L_Shoulder", "Chest"), ("R_Shoulder", "Chest"),
)


@dataclass(frozen=True)
class PlayerIndex:
    """Addresses of one player in the compiled model (empty arrays/slices where absent)."""

    body_ids: np.ndarray
    """(24,) body ids in body order (empty for a kinematic racket)."""
    qpos: slice
    """This player's free joint + hinges in qpos (76 wide; 7 for a kinematic racket)."""
    qvel: slice
    """This player's dofs in qvel (75 wide; 6 for a kinematic racket)."""
    actuators: slice
    """This player's 69 actuators in ctrl (empty for a kinematic racket)."""
    racket_body: int
    racket_geom: int
    racket_site: int
    body_geoms: np.ndarray
    """Geom ids of the 24 body geoms (empty for a kinematic racket)."""
    foot_geoms: np.ndarray
    """Geom ids of ankle and toe boxes."""
    rest_height: float
    """Pelvis height of the initial keyframe (0 for a kinematic racket)."""


@dataclass(frozen=True)
class SceneIndex:
    """Every address the backend and the environment need, looked up once after compiling."""

    sport: str
    players: tuple[PlayerIndex, ...]
    kinematic: bool
    """True when the players are scripted free-floating rackets (no humanoids, no actuators)."""
    ball_body: int
    """Ball body id (-1 without a ball)."""
    ball_geom: int
    ball_qpos: slice
    """The ball's free joint in qpos: position (3) then quaternion (4); empty without a ball."""
    ball_qvel: slice
    """The ball's free joint in qvel: linear velocity (world, 3) then angular (local, 3)."""
    ball_radius: float
    surface_geoms: np.ndarray
    """Table top (table tennis) or court (tennis)."""
    net_geoms: np.ndarray
    floor_geoms: np.ndarray
    """The ground around the table (table tennis) or nothing (tennis: the court is the ground)."""
    ground_geoms: np.ndarray
    """Geoms the players stand on (floor, or court): non-foot contact with them is a fall."""
    timestep: float
    n_substeps: int
    control_dt: float
    contact_kinds: tuple[str, ...] = CONTACT_KINDS

    @property
    def num_players(self) -> int:
        """Players in the scene (0, 1 or 2)."""
        return len(self.players)

    @property
    def actuators_per_player(self) -> int:
        """69 for humanoids, 0 for kinematic rackets."""
        return 0 if self.kinematic or not self.players else NUM_ACTUATORS


@dataclass
class Scene:
    """A compiled scene: the model, the spec it came from (for XML export) and its index."""

    model: mujoco.MjModel
    spec: mujoco.MjSpec
    index: SceneIndex
    preset: SportPreset
    players: PlayerKind
    names: tuple[HumanoidNames, ...] = field(default=())

    @property
    def xml(self) -> str:
        """The scene as MJCF text (for inspection or ``mujoco.viewer``)."""
        return self.spec.to_xml()

    def make_data(self) -> mujoco.MjData:
        """A fresh MjData at the initial keyframe, forward kinematics done."""
        d = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, d, 0)
        mujoco.mj_forward(self.model, d)
        return d


def _apply_physics(spec: mujoco.MjSpec, phys: PhysicsConfig) -> None:
    opt = spec.option
    opt.timestep = phys.timestep
    opt.integrator = _INTEGRATOR[phys.integrator]
    opt.solver = _SOLVER[phys.solver]
    opt.cone = _CONE[phys.cone]
    opt.iterations = phys.iterations
    opt.ls_iterations = phys.ls_iterations
    opt.tolerance = phys.tolerance
    # NaNs must surface as `unstable`, not silently reset the world to qpos0
    opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET


def _pair(spec: mujoco.MjSpec, g1: str, g2: str, c: ContactConfig) -> None:
    spec.add_pair(
        geomname1=g1, geomname2=g2, condim=3, solref=list(c.solref), solimp=list(c.solimp),
        friction=[c.friction, c.friction, 0.005, 0.0001, 0.0001],
    )


def _add_arena(spec: mujoco.MjSpec, sc: SceneConfig, sport: str, phys: PhysicsConfig, ground_bits: tuple[int, int]) -> dict[str, list[str]]:
    """Floor, table or court, net; returns geom names by role."""
    wb = spec.worldbody
    ct, ca = ground_bits
    fr = [phys.floor_friction, 0.005, 0.0001]
    roles: dict[str, list[str]] = {"surface": [], "net": [], "floor": [], "ground": []}
    half = [sc.floor_half_size, sc.floor_half_size, 0.1]
    if sport == "ground" or sc.kind == "table":
        wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=half, contype=ct, conaffinity=ca,
                    friction=fr, solref=list(phys.floor_solref), rgba=[0.35, 0.4, 0.45, 1])
        roles["floor"].append("floor")
        roles["ground"].append("floor")
    if sport == "ground":
        return roles
    table_bits = (ct, ca) if phys.contact_filter == "all" else (0, 0)
    if sc.kind == "table":
        wb.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX,
                    pos=[0, 0, sc.surface_height - sc.surface_half_thickness],
                    size=[sc.length / 2, sc.width / 2, sc.surface_half_thickness],
                    contype=table_bits[0], conaffinity=table_bits[1], rgba=[0.1, 0.3, 0.6, 1])
        roles["surface"].append("table")
    else:
        wb.add_geom(name="court", type=mujoco.mjtGeom.mjGEOM_PLANE, size=half, contype=ct, conaffinity=ca,
                    friction=fr, solref=list(phys.floor_solref), rgba=[0.2, 0.45, 0.3, 1])
        roles["surface"].append("court")
        roles["ground"].append("court")
    wb.add_geom(name="net", type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=[0, 0, sc.surface_height + sc.net_height / 2],
                size=[sc.net_half_thickness, sc.width / 2 + sc.net_overhang, sc.net_height / 2],
                contype=table_bits[0], conaffinity=table_bits[1], rgba=[0.9, 0.9, 0.9, 0.6])
    roles["net"].append("net")
    return roles


def _kinematic_racket(spec: mujoco.MjSpec, p: int, sc: SceneConfig, start: tuple[float, float]) -> tuple[str, str, str, str]:
    """A gravity-compensated free racket facing the net, for scripted players."""
    facing = 1.0 if p == 0 else -1.0
    # z (face normal) towards the net: +90 deg about y maps z -> +x; player 1 also turns 180 about z
    q_y = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])
    q = q_y if p == 0 else np.array([0.0, -q_y[2], 0.0, q_y[0]])  # (0,0,0,1) * q_y
    pos = [start[0] + facing * 0.5, start[1] - facing * 0.3, sc.surface_height + 0.3 if sc.kind == "table" else 1.0]
    body = spec.worldbody.add_body(name=f"p{p}_racket", pos=pos, quat=q.tolist(), gravcomp=1.0)
    body.add_freejoint(name=f"p{p}_racket_root")
    gname, sname = add_racket_geoms(body, f"p{p}_", sc.racket, sc.racket.kinematic_mass, [0.7, 0.1, 0.1, 1])
    return body.name, gname, sname, f"p{p}_racket_root"


def build_scene(
    preset: SportPreset,
    num_players: int = 1,
    players: PlayerKind = "humanoid",
    with_ball: bool = True,
    sport: Literal["table_tennis", "tennis", "ground"] | None = None,
    offsets: list[np.ndarray | None] | None = None,
) -> Scene:
    """Compile the preset's scene with ``num_players`` (0-2) humanoids or kinematic rackets.

    ``sport="ground"`` gives a flat floor with humanoids only (motion-tracking trainer): no
    table, net, ball or racket. ``offsets`` optionally gives per-player (24, 3) Z-up body-order
    bone offsets (e.g. from SMPL betas); None is the neutral shape.
    """
    sport = sport or preset.sport
    if num_players not in (0, 1, 2):
        raise ConfigError("build_scene", "num_players", f"expected 0, 1 or 2, found {num_players}")
    if players not in ("humanoid", "kinematic_racket"):
        raise ConfigError("build_scene", "players", f"expected 'humanoid' or 'kinematic_racket', found {players!r}")
    if sport == "ground" and players != "humanoid":
        raise ConfigError("build_scene", "players", "the ground scene holds humanoids only")
    offsets = offsets or [None] * num_players
    if len(offsets) != num_players:
        raise ConfigError("build_scene", "offsets", f"expected {num_players} entries (one per player), found {len(offsets)}")
    sc, phys = preset.scene, preset.physics
    with_ball = with_ball and sport != "ground"
    spec = mujoco.MjSpec()
    spec.modelname = f"lma_{sport}"
    spec.compiler.degree = False  # joint ranges are in radians
    _apply_physics(spec, phys)
    spec.worldbody.add_light(name="sun", pos=[0, 0, 6], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    everything = phys.contact_filter == "all"
    body_bits = Collision(1, 1) if everything else Collision(1, 0)
    roles = _add_arena(spec, sc, sport, phys, ground_bits=(1, 1) if everything else (0, 1))

    names: list[HumanoidNames] = []
    kin: list[tuple[str, str, str, str]] = []
    for p in range(num_players):
        start = sc.player_start[p]
        if players == "humanoid":
            names.append(add_humanoid(
                spec, prefix=f"p{p}_", cfg=preset.humanoid, collision=body_bits,
                pos=(start[0], start[1], 0.0), yaw=0.0 if p == 0 else np.pi, offsets=offsets[p],
                racket=None if sport == "ground" else sc.racket,
                rgba=(0.3, 0.7, 0.3, 1) if p == 0 else (0.9, 0.55, 0.2, 1),
            ))
            if everything:
                for a, b in _PHC_EXCLUDES:
                    spec.add_exclude(bodyname1=f"p{p}_{a}", bodyname2=f"p{p}_{b}")
        else:
            kin.append(_kinematic_racket(spec, p, sc, start))
    if with_ball:
        ball = spec.worldbody.add_body(name="ball", pos=list(sc.ball.start_pos))
        ball.add_freejoint(name="ball_root")
        bgeom = ball.add_geom(name="ball", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[sc.ball.radius, 0, 0],
                              mass=sc.ball.mass, typeinertia=mujoco.mjtGeomInertia.mjINERTIA_SHELL,
                              contype=0, conaffinity=0, rgba=[1.0, 0.55, 0.1, 1])
        if sc.ball.drag_coefficient > 0:
            # Air only matters for the ball: MuJoCo's ellipsoid model on the ball with blunt drag
            # alone (no slender drag, angular drag, Kutta or Magnus lift), so the flight obeys
            # a = g - k |v| v exactly as ball.py predicts. Other bodies get the inertia-box model
            # of the same air, which is negligible at human speeds.
            # MuJoCo's blunt drag is C rho A |v| v (no 1/2, measured: the flight matches
            # k = rho C_d A / 2m only with C = C_d / 2).
            spec.option.density = sc.ball.air_density
            bgeom.fluid_ellipsoid = 1.0
            bgeom.fluid_coefs = [0.5 * sc.ball.drag_coefficient, 0.0, 0.0, 0.0, 0.0]
        for g in roles["surface"]:
            _pair(spec, "ball", g, sc.ball_surface)
        for g in roles["net"]:
            _pair(spec, "ball", g, sc.ball_net)
        for g in roles["floor"]:
            _pair(spec, "ball", g, sc.ball_floor)
        for h in names:
            _pair(spec, "ball", h.racket_geom, sc.ball_racket)
            # Not the hand that holds the racket: the face overlaps the hand box, so a ball struck
            # on the face centre would touch the hand first and count as a body fault
            # (SMPLOlympics replaces the R_Hand geom by the paddle for the same reason).
            for g in h.geoms:
                if g != f"{h.prefix}{RACKET_HAND}_geom":
                    _pair(spec, "ball", g, sc.ball_body)
        for _, g, _, _ in kin:
            _pair(spec, "ball", g, sc.ball_racket)

    model = spec.compile()
    spec.add_key(name="init", qpos=model.qpos0.tolist(), ctrl=[0.0] * model.nu)
    model = spec.compile()
    index = _make_index(model, sport, sc, phys, names, kin, with_ball, roles)
    return Scene(model=model, spec=spec, index=index, preset=preset, players=players, names=tuple(names))


def _ids(model: mujoco.MjModel, kind: mujoco.mjtObj, names) -> np.ndarray:
    return np.array([mujoco.mj_name2id(model, kind, n) for n in names], dtype=np.int64)


def _make_index(model, sport, sc, phys, names, kin, with_ball, roles) -> SceneIndex:
    G, B, J, A, S = (mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT,
                     mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_SITE)
    empty = np.zeros(0, dtype=np.int64)
    players = []
    for h in names:
        jid = mujoco.mj_name2id(model, J, h.root_joint)
        qa, va = model.jnt_qposadr[jid], model.jnt_dofadr[jid]
        acts = _ids(model, A, h.actuators)
        assert np.all(np.diff(acts) == 1), "actuators of one player must be contiguous"
        players.append(PlayerIndex(
            body_ids=_ids(model, B, h.bodies), qpos=slice(qa, qa + 76), qvel=slice(va, va + 75),
            actuators=slice(int(acts[0]), int(acts[-1]) + 1),
            racket_body=mujoco.mj_name2id(model, B, h.racket_body) if h.racket_body else -1,
            racket_geom=mujoco.mj_name2id(model, G, h.racket_geom) if h.racket_geom else -1,
            racket_site=mujoco.mj_name2id(model, S, h.racket_site) if h.racket_site else -1,
            body_geoms=_ids(model, G, h.geoms), foot_geoms=_ids(model, G, h.foot_geoms),
            rest_height=h.rest_height,
        ))
    for body, geom, site, joint in kin:
        jid = mujoco.mj_name2id(model, J, joint)
        qa, va = model.jnt_qposadr[jid], model.jnt_dofadr[jid]
        players.append(PlayerIndex(
            body_ids=empty, qpos=slice(qa, qa + 7), qvel=slice(va, va + 6), actuators=slice(0, 0),
            racket_body=mujoco.mj_name2id(model, B, body), racket_geom=mujoco.mj_name2id(model, G, geom),
            racket_site=mujoco.mj_name2id(model, S, site), body_geoms=empty, foot_geoms=empty, rest_height=0.0,
        ))
    if with_ball:
        jid = mujoco.mj_name2id(model, J, "ball_root")
        qa, va = model.jnt_qposadr[jid], model.jnt_dofadr[jid]
        ball_body, ball_geom = mujoco.mj_name2id(model, B, "ball"), mujoco.mj_name2id(model, G, "ball")
        ball_q, ball_v = slice(qa, qa + 7), slice(va, va + 6)
    else:
        ball_body = ball_geom = -1
        ball_q = ball_v = slice(0, 0)
    return SceneIndex(
        sport=sport, players=tuple(players), kinematic=bool(kin), ball_body=ball_body, ball_geom=ball_geom,
        ball_qpos=ball_q, ball_qvel=ball_v, ball_radius=sc.ball.radius if with_ball else 0.0,
        surface_geoms=_ids(model, G, roles["surface"]), net_geoms=_ids(model, G, roles["net"]),
        floor_geoms=_ids(model, G, roles["floor"]), ground_geoms=_ids(model, G, roles["ground"]),
        timestep=phys.timestep, n_substeps=phys.n_substeps, control_dt=phys.control_dt,
    )
