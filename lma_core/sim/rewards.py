"""Task rewards r_g of the paper (Appendix A.2, Eq. 5 and Eq. 6), the match reward and the mix.

Symbols (per world and player; distances in metres):

- ``d_br``: distance between the ball centre and the racket face centre.
- ``d_st``: distance between the agent's pelvis and its target position p_self*.
- ``d_lt``: horizontal distance between the ball's landing position and the target p_ball*.
  Once the ball has landed in the opponent's half after the agent's hit, the real contact point
  is used; before that, the landing predicted from the current ball state (SMPLOlympics uses the
  prediction throughout). It only enters terms gated by N_c > 0 or N_l > 0.
- ``n_z``: z component of the racket face normal, taken as ``|n . z|`` because the face has two
  sides (SMPLOlympics does the same); 0 = face vertical, 1 = face horizontal.
- ``N_c``: racket contacts of the agent, ``N_l``: ball landings in the opponent's half, both
  since the agent's counters were last reset (when the opponent returns the ball or the machine
  launches a new one).
- ``N_o``: balls the agent returned successfully (landed in the opponent's half) so far in the
  episode. The paper does not define it; SMPLOlympics adds the count of balls played so far.
- ``z_b``: ball height (world z, m).
- ``I(.)``: indicator, 1 when the condition holds.
"""

from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor

from lma_core.sim.env_config import ReturnShaping, RewardConfig

StyleReward = Callable[..., Tensor]
"""A style reward (e.g. AMP's discriminator reward r_AMP): called with keyword arguments
``state`` (the backend's WorldState) and ``obs`` (the env's observation dict), returns ``(N,P)``."""


def table_tennis_reward(n_c: Tensor, d_br: Tensor, d_st: Tensor, n_z: Tensor, d_lt: Tensor, n_o: Tensor) -> Tensor:
    """Paper Eq. 5 (table tennis):

    r = I(N_c = 0) exp(-4 d_br^2 - 4 d_st^2 - n_z)
      + I(N_c > 0) exp(-4 d_st^2) (exp(-4 d_lt^2) + 2 + N_o)
      + I(N_c > 0 and d_lt < 0.01) exp(-4 d_st^2)
    """
    before = (n_c == 0).to(d_br.dtype)
    after = 1.0 - before
    stay = torch.exp(-4 * d_st ** 2)
    return (before * torch.exp(-4 * d_br ** 2 - 4 * d_st ** 2 - n_z)
            + after * stay * (torch.exp(-4 * d_lt ** 2) + 2 + n_o.to(d_br.dtype))
            + after * (d_lt < 0.01).to(d_br.dtype) * stay)


def tennis_reward(n_c: Tensor, n_l: Tensor, d_br: Tensor, d_st: Tensor, d_lt: Tensor, z_b: Tensor) -> Tensor:
    """Paper Eq. 6 (tennis):

    r = I(N_c = 0) exp(-d_br^2 - 2 d_st^2)
      + I(N_c > 0 and z_b < 3) exp(-d_lt^2) (exp(-2 d_st^2) + 0.1)
      + I(N_l > 0 and z_b < 3) (exp(-2 d_st^2) + 0.1)
      + I(N_l > 0 and d_lt < 0.1) (exp(-2 d_st^2) + 0.1)
    """
    f = d_br.dtype
    low = (z_b < 3).to(f)
    hit = (n_c > 0).to(f)
    landed = (n_l > 0).to(f)
    stay = torch.exp(-2 * d_st ** 2) + 0.1
    return ((1 - hit) * torch.exp(-d_br ** 2 - 2 * d_st ** 2)
            + hit * low * torch.exp(-d_lt ** 2) * stay
            + landed * low * stay
            + landed * (d_lt < 0.1).to(f) * stay)


def return_reward(sh: ReturnShaping, *, n_c: Tensor, n_l: Tensor, n_o: Tensor, d_br: Tensor, d_st: Tensor,
                  d_lt: Tensor, n_z: Tensor, valid: Tensor, d_bp: Tensor | None = None) -> Tensor:
    """The "return" r_g: Eq. 5's structure, paid only for shots that can become returns.

    Measured on the shipped table-tennis policy trained on Eq. 5: only 12 % of its racket contacts
    sent the ball toward the opponent, yet Eq. 5 pays at least 2 per step after any contact, so
    touching the ball was the optimum; and ``exp(-4 d_lt^2)`` is ~0 at its 1-2.6 m misses, so it
    had no aiming signal. With ``stay = exp(-k_stay d_st^2)`` and ``valid`` = the shot leaves the
    racket toward the opponent, from a solid face contact, with at most ``max_contacts`` contacts
    (SMPLOlympics' conditions, :meth:`SportVecEnv._shot_valid`)::

        r = I(N_c = 0) exp(-k_br d_br^2 - k_st d_st^2 - k_nz n_z)                 approach
          + I(N_c = 0) w_bp exp(-k_bp d_bp^2)                                      on the ball's path
          + I(N_c > 0) valid stay (c_post + w exp(-d_lt / lambda) + N_o)          a live shot
          + I(N_c > 0) valid I(N_l > 0) I(d_lt < r_bonus) bonus stay               landed on target
          + I(N_c > 0) (1 - valid) invalid_penalty                                 a wasted touch

    At most one legal far-side bounce is implied: a second landing ends the ball (the rules).
    Every argument is ``(N,P)``; ``valid`` is bool. ``d_bp`` (racket to the ball's predicted
    crossing of the racket's x plane) is needed only with ``intercept_weight > 0``.
    """
    f = d_br.dtype
    before = (n_c == 0).to(f)
    after = 1.0 - before
    ok = valid.to(f) * (n_c <= sh.max_contacts).to(f)
    stay = torch.exp(-sh.stay_k * d_st ** 2)
    approach = torch.exp(-sh.approach_k_br * d_br ** 2 - sh.approach_k_st * d_st ** 2 - sh.approach_k_nz * n_z)
    if sh.intercept_weight > 0.0:
        if d_bp is None:
            raise ValueError("intercept_weight > 0 needs d_bp, the racket's distance from the ball's predicted path")
        approach = approach + sh.intercept_weight * torch.exp(-sh.intercept_k * d_bp ** 2)
    live = sh.post_constant + sh.landing_weight * torch.exp(-d_lt / sh.landing_scale) + (n_o.to(f) if sh.count_returns else 0.0)
    on_target = (n_l > 0).to(f) * (d_lt < sh.bonus_radius).to(f) * sh.bonus
    return before * approach + after * ok * stay * (live + on_target) + after * (1.0 - ok) * sh.invalid_penalty


def task_reward(cfg: RewardConfig, *, n_c: Tensor, n_l: Tensor, n_o: Tensor, d_br: Tensor, d_st: Tensor,
                d_lt: Tensor, n_z: Tensor, z_b: Tensor, valid: Tensor | None = None,
                d_bp: Tensor | None = None) -> Tensor:
    """r_g of the configured formula (Eq. 5, Eq. 6 or "return"); every argument ``(N,P)``.

    ``valid`` (the shot conditions of :func:`return_reward`) is needed by "return" only."""
    if cfg.formula == "table_tennis":
        return table_tennis_reward(n_c, d_br, d_st, n_z, d_lt, n_o)
    if cfg.formula == "tennis":
        return tennis_reward(n_c, n_l, d_br, d_st, d_lt, z_b)
    if valid is None:
        raise ValueError('the "return" reward needs the shot-validity mask')
    return return_reward(cfg.shaping, n_c=n_c, n_l=n_l, n_o=n_o, d_br=d_br, d_st=d_st, d_lt=d_lt, n_z=n_z, valid=valid,
                         d_bp=d_bp)


def match_reward(cfg: RewardConfig, winner: Tensor, num_players: int) -> Tensor:
    """r_match ``(N,P)``: ``match_win`` to the winner, ``match_loss`` to the loser, 0 otherwise.

    ``winner (N,)`` is the winning player, or -1 while the point goes on / without a winner.
    """
    players = torch.arange(num_players, device=winner.device)
    won = winner.unsqueeze(-1) == players
    lost = (winner.unsqueeze(-1) >= 0) & ~won
    return won.float() * cfg.match_win + lost.float() * cfg.match_loss


def combine(cfg: RewardConfig, r_g: Tensor, r_match: Tensor | None = None, r_style: Tensor | None = None) -> Tensor:
    """The reward handed to the learner.

    Task / rally: r_g. Match: r_g + r_match (paper §4.1). With a style reward plugged in (tennis
    task stage: r_AMP), ``task_weight * r_g + style_weight * r_style`` replaces r_g
    (paper A.2: 0.5 r_g + 0.5 r_AMP). Without one, the weights are not applied.
    """
    r = r_g if r_style is None else cfg.task_weight * r_g + cfg.style_weight * r_style
    return r if r_match is None else r + r_match


def racket_normal_z(racket_quat: Tensor) -> Tensor:
    """``|n . z|`` of the racket face normal (its local z axis) from w-first quaternions ``(..., 4)``."""
    w, x, y, _ = racket_quat.unbind(-1)
    # third column of the rotation matrix, z component: 1 - 2 (x^2 + y^2)
    return (1 - 2 * (x * x + y * y)).abs() / racket_quat.pow(2).sum(-1)
