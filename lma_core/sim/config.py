"""Typed configuration of the physical world: humanoid, racket, ball, table/court, physics.

Defaults are the table-tennis values; ``presets/tennis.toml`` overrides what differs. Every
field a user might want to change lives here, not in code (MuJoCo enums are mapped in
:mod:`lma_core.sim.scene`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from lma_core.sim.constants import ACTION_SCALE, PHC_GAINS


@dataclass(frozen=True, kw_only=True)
class HumanoidConfig:
    """The SMPL humanoid's actuation and contact settings (geometry is in constants)."""

    gain_overrides: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    """Per-body (kp, kd, force limit) replacing PHC's gains for all three hinges of that body."""
    action_scale_overrides: dict[str, float] = field(default_factory=dict)
    """Per-hinge (e.g. ``L_Knee_y``) PD-target scale replacing PHC's (pi; knee flexion 5)."""
    clip_actions: bool = True
    """Clip actions to [-1, 1] before scaling them to PD targets."""
    armature: float = 0.05
    """Rotor inertia added to every hinge (kg m^2). PHC uses 0.02 (Isaac Gym); MuJoCo at the
    1/90 s step needs >= 0.03 for the PD statue to stand (see presets/table_tennis.toml)."""
    damping: Literal["joint", "actuator"] = "joint"
    """Where the PD's kd lives. "joint": passive hinge damping (implicit, never clamped), the
    actuator gives the force-limited kp term; "actuator": ``<position kv>`` with the whole PD
    force clamped. MuJoCo drops the implicit kv derivative while the force saturates, so at
    1/120 s a light body driven into its force limit overshoots and can blow up ("joint" is stable)."""
    joint_damping: float = 0.0
    """Extra passive damping on every hinge (N m s/rad), on top of the PD's kd."""
    limited: bool = True
    """Enforce the hinge ranges (+-pi, shoulders/elbows +-4 pi)."""
    friction: float = 1.0
    """Sliding friction of body geoms (feet on the floor)."""
    start_clearance: float = 0.002
    """Gap (m) between the lowest geom and the floor in the initial keyframe."""

    def __post_init__(self) -> None:
        bad = sorted(set(self.gain_overrides) - set(PHC_GAINS))
        if bad:
            raise ValueError(f"gain_overrides: unknown body {bad[0]!r}; bodies: {', '.join(PHC_GAINS)}")
        bad = sorted(set(self.action_scale_overrides) - set(ACTION_SCALE))
        if bad:
            raise ValueError(f"action_scale_overrides: unknown hinge {bad[0]!r} (names like 'L_Knee_y')")

    def gains(self) -> dict[str, tuple[float, float, float]]:
        """PHC gains with this config's overrides applied, per body."""
        return {**PHC_GAINS, **{k: tuple(v) for k, v in self.gain_overrides.items()}}

    def action_scale(self) -> dict[str, float]:
        """PD-target scale per hinge with overrides applied."""
        return {**ACTION_SCALE, **self.action_scale_overrides}


@dataclass(frozen=True, kw_only=True)
class ContactConfig:
    """Parameters of one kind of ball contact (an explicit MuJoCo ``<pair>``)."""

    solref: tuple[float, float] = (0.01, 0.7)
    """MuJoCo solref: (timeconst, dampratio), or (-stiffness, -damping) per unit mass. The
    stiff negative form is only stable where the ball takes short steps (table, net, floor,
    racket: see ``ball_contact_dt``); the presets tune each pair to the rebound rules."""
    solimp: tuple[float, float, float, float, float] = (0.0, 0.99, 0.01, 0.5, 2.0)
    """MuJoCo solimp (dmin, dmax, width, midpoint, power). The impedance ramps from 0 to 0.99 over
    the first centimetre of penetration, so the bounce barely depends on where between two
    physics steps the ball first touches (restitution spread +-0.6 % instead of +-4 %)."""
    friction: float = 0.3
    """Sliding friction coefficient (condim 3: tangential friction gives spin off the racket)."""


@dataclass(frozen=True, kw_only=True)
class BallConfig:
    """The ball: a hollow sphere, free joint."""

    radius: float = 0.02
    """Radius (m): table tennis 2 cm, tennis 3.2 cm."""
    mass: float = 0.0027
    """Mass (kg): table tennis 2.7 g, tennis 57 g."""
    start_pos: tuple[float, float, float] = (1.0, 0.0, 1.1)
    """Ball position in the initial keyframe (the env launches it from wherever it wants)."""
    drag_coefficient: float = 0.0
    """Quadratic air-drag coefficient C_d of the ball (real balls ~0.4-0.5). 0 = no air, as in
    SMPLOlympics (its drag code is never called). When > 0 the physics applies MuJoCo's
    ellipsoid fluid model to the ball (blunt drag only: no Magnus lift) and every prediction
    (p_self*, landing) integrates the same drag, ``k = rho C_d pi r^2 / (2 m)``."""
    air_density: float = 1.225
    """Air density rho (kg/m^3) used when ``drag_coefficient > 0``."""

    def __post_init__(self) -> None:
        if self.drag_coefficient < 0 or self.air_density <= 0:
            raise ValueError(f"ball drag_coefficient must be >= 0 and air_density > 0, "
                             f"found {self.drag_coefficient} and {self.air_density}")

    @property
    def drag(self) -> float:
        """k (1/m): the drag acceleration is ``-k |v| v``."""
        return self.air_density * self.drag_coefficient * 3.141592653589793 * self.radius**2 / (2.0 * self.mass)


@dataclass(frozen=True, kw_only=True)
class RacketConfig:
    """The racket on the right hand: a disc head (the face) and a handle."""

    head_radius: float = 0.08
    """Face radius (m): table tennis 8 cm, tennis 15 cm."""
    head_distance: float = 0.12
    """Distance (m) from the right wrist joint to the face centre, along the hand."""
    head_half_thickness: float = 0.006
    """Half thickness (m) of the face's collision disc."""
    handle_length: float = 0.10
    """Handle length (m), from the face rim towards the wrist (visual and mass only)."""
    handle_radius: float = 0.013
    """Handle radius (m)."""
    mass: float = 0.17
    """Total racket mass (kg): paddle ~170 g, tennis racket ~300 g."""
    kinematic_mass: float = 1.0
    """Mass (kg) of a free-floating scripted racket (gravity-compensated)."""


@dataclass(frozen=True, kw_only=True)
class SceneConfig:
    """Table or court, net, floor, ball, racket and where the players start."""

    kind: Literal["table", "court"] = "table"
    """A table on a floor (table tennis) or a court that is the ground (tennis)."""
    length: float = 2.74
    """Table/court length along x (m)."""
    width: float = 1.525
    """Table/court width along y (m)."""
    surface_height: float = 0.76
    """Height of the playing surface (m): table top 0.76, court 0."""
    surface_half_thickness: float = 0.15
    """Half thickness of the table's collision box (thick, so a fast ball cannot pass through)."""
    net_height: float = 0.1525
    """Net height above the surface (m)."""
    net_overhang: float = 0.1525
    """How far the net extends beyond each side line (m)."""
    net_half_thickness: float = 0.01
    """Half thickness (m) of the net's collision box."""
    floor_half_size: float = 20.0
    """Half size of the floor plane (m)."""
    player_start: tuple[tuple[float, float], tuple[float, float]] = ((-2.0, 0.0), (2.0, 0.0))
    """Pelvis (x, y) of player 0 (facing +x) and player 1 (facing -x) in the initial keyframe."""
    ball: BallConfig = field(default_factory=BallConfig)
    """The ball."""
    racket: RacketConfig = field(default_factory=RacketConfig)
    """The racket."""
    ball_surface: ContactConfig = field(default_factory=ContactConfig)
    """Ball vs table top (table tennis) or court (tennis)."""
    ball_net: ContactConfig = field(default_factory=ContactConfig)
    """Ball vs net."""
    ball_racket: ContactConfig = field(default_factory=ContactConfig)
    """Ball vs racket face."""
    ball_floor: ContactConfig = field(default_factory=ContactConfig)
    """Ball vs the floor around the table (table tennis only)."""
    ball_body: ContactConfig = field(default_factory=ContactConfig)
    """Ball vs any humanoid body geom (a fault): keep it in the (timeconst, dampratio) form."""


@dataclass(frozen=True, kw_only=True)
class PhysicsConfig:
    """Integrator, timestep and solver settings (mapped to MuJoCo enums in scene.py)."""

    timestep: float = 1.0 / 90.0
    """Physics timestep (s)."""
    n_substeps: int = 3
    """Physics steps per control step; control_dt = timestep * n_substeps."""
    control_hz: float = 30.0
    """Control frequency (paper A.1: 30 Hz); must equal 1 / (timestep * n_substeps)."""
    integrator: Literal["euler", "implicit", "implicitfast", "rk4"] = "implicitfast"
    """MuJoCo integrator (implicitfast: stiff PD damping at large steps)."""
    solver: Literal["newton", "cg", "pgs"] = "newton"
    """Constraint solver."""
    iterations: int = 20
    """Maximum solver iterations."""
    ls_iterations: int = 10
    """Maximum line-search iterations."""
    tolerance: float = 1e-8
    """Solver tolerance (early exit)."""
    cone: Literal["pyramidal", "elliptic"] = "pyramidal"
    """Friction cone."""
    floor_friction: float = 1.0
    """Sliding friction of the floor/court for the feet."""
    floor_solref: tuple[float, float] = (0.02, 1.0)
    """solref of body-vs-floor contacts."""
    ball_refine_travel: float = 0.5
    """When the ball is about to touch something, split a physics step so it moves at most this
    fraction of its radius per (shorter) step relative to the racket."""
    ball_contact_dt: float = 1.0 / 960.0
    """Longest physics step (s) while the ball may be touching something (stiff ball contacts)."""
    ball_refine_max: int = 16
    """Most pieces one physics step is split into for the ball."""
    ball_lookahead: float = 1.5
    """A physics step is split when the ball is closer to something than this many steps of
    closing travel (1 would do at constant speed; the margin covers gravity and racket acceleration)."""
    contact_filter: Literal["sport", "all"] = "sport"
    """'sport': only meaningful pairs collide; 'all': every geom pair (for benchmarks only)."""

    def __post_init__(self) -> None:
        if self.timestep <= 0 or self.n_substeps < 1:
            raise ValueError("timestep must be > 0 and n_substeps >= 1")
        control = self.timestep * self.n_substeps
        if abs(control * self.control_hz - 1.0) > 1e-6:
            raise ValueError(
                f"timestep * n_substeps = {control:.6f} s but control_hz = {self.control_hz} "
                f"needs {1 / self.control_hz:.6f} s"
            )

    @property
    def control_dt(self) -> float:
        """Seconds per control step."""
        return self.timestep * self.n_substeps
