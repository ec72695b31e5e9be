"""Ball events from the backend's real contacts, and the rally state that interprets them.

Each control step the backend reports, per world, which kinds of ball contact happened
(``CONTACT_KINDS``: racket_0, racket_1, surface, net, floor, body_0, body_1), where and in which
physics substep. :class:`Rally` replays them in time order (batched over the worlds: the loop runs
over at most ``max_events_per_step`` event slots, never over worlds) and keeps the few numbers the
rules and rewards need:

- ``striker`` who hit last (-1: the ball machine) and ``target_side`` the half the ball must land
  in next; the player owning that half is the receiver (in one-player task mode half 1 belongs to
  the machine, which never misses).
- ``n_c (N,P)`` racket contacts (N_c) and ``n_l (N,P)`` landings in the opponent's half (N_l) since
  the player's counters were last reset: they reset when the opponent returns the ball (paper
  A.2) and, in task mode, when the machine launches a new ball.
- ``n_o (N,P)`` balls the player returned successfully (landed in the opponent's half) so far in
  the episode: SMPLOlympics' meaning of N_o in Eq. 5.

Rules (paper A.1 "the ball is missed or goes out", plus SMPLOlympics' failure cases):

- a contact that already held at the end of the previous step and still holds at the start of
  this one is the same touch (bounces and hits that straddle a step boundary, a ball resting on
  or carried by the racket count once).
- a racket contact by the receiver is a return. Touching a ball that is not
  yours (you are neither receiver nor the last striker) is a fault ("wrong_player"); with
  ``volley_is_fault`` hitting before the ball bounced in your half is one ("volley").
- the first in-bounds landing in the target half is legal (N_l += 1 and N_o += 1 for the
  striker); a second landing there, a landing outside the lines or on the floor after a legal
  bounce means the receiver missed ("missed"); without a legal bounce it is the striker's fault
  ("out"; "own_side" when it lands in the striker's own half, e.g. after clipping the net).
- the ball touching a body part other than the racket is that player's fault ("body").
- a net touch alone is no fault (a let in play); it is reported as an event.

A fault by the machine (a launch that fails) or a "miss" by the machine's half in task mode is no
fault of the agent: the world relaunches instead (``relaunch``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from lma_core.sim.ball import Court, in_half
from lma_core.sim.constants import CONTACT_KINDS
from lma_core.sim.env_config import EpisodeConfig

RACKET = (CONTACT_KINDS.index("racket_0"), CONTACT_KINDS.index("racket_1"))
BODY = (CONTACT_KINDS.index("body_0"), CONTACT_KINDS.index("body_1"))
SURFACE = CONTACT_KINDS.index("surface")
NET = CONTACT_KINDS.index("net")
FLOOR = CONTACT_KINDS.index("floor")

REASONS = ("none", "out", "own_side", "missed", "body", "wrong_player", "volley", "too_high",
           "out_of_play", "stalled", "fall")
"""Fault reason codes (``Rally.reason`` holds the index): why a point ended."""
REASON = {name: i for i, name in enumerate(REASONS)}
MACHINE = -1
"""``striker`` / fault owner value of the ball machine."""


@dataclass
class StepEvents:
    """What happened in the worlds during one control step (all ``(N,)`` or ``(N,P)`` tensors)."""

    hit: Tensor
    """(N,P) bool: a new racket contact of the player."""
    stroke: Tensor
    """(N,P) bool: the hit was the receiver's return (not a carry, not a fault): the rally goes on."""
    hit_pos: Tensor
    """(N,P,3) where (zeros where no hit)."""
    hit_time: Tensor
    """(N,P) episode time (s) of the hit, from the contact's substep (NaN where no hit)."""
    returned: Tensor
    """(N,P) bool: the player's ball landed legally in the opponent's half (a successful return)."""
    landed: Tensor
    """(N,2) bool: a ball landing on half 0 / half 1 (in or out of bounds), any legality."""
    land_pos: Tensor
    """(N,3) position of the step's first landing (zeros where none)."""
    net: Tensor
    """(N,) bool: the ball touched the net."""
    out: Tensor
    """(N,) bool: the ball landed outside the lines or on the floor without a legal bounce."""
    second_bounce: Tensor
    """(N,) bool: a second landing after the legal bounce (the receiver missed the ball)."""
    body: Tensor
    """(N,P) bool: the ball touched the player's body (not the racket)."""
    dropped: Tensor
    """(N,) int: contacts of the step beyond ``max_events_per_step`` that were not handled."""


class Rally:
    """Per-world rally state, updated from each step's contacts (why a class: the rules need memory)."""

    def __init__(self, num_worlds: int, num_players: int, court: Court, ep: EpisodeConfig,
                 device: torch.device, substep_dt: float):
        self.n, self.p, self.court, self.ep = num_worlds, num_players, court, ep
        self.device, self.substep_dt = device, substep_dt
        z = torch.zeros(num_worlds, dtype=torch.long, device=device)
        zp = torch.zeros(num_worlds, num_players, dtype=torch.long, device=device)
        self.striker = z - 1
        self.target_side = z.clone()
        self.bounced = torch.zeros(num_worlds, dtype=torch.bool, device=device)
        self.landing_pos = torch.full((num_worlds, 3), float("nan"), device=device)
        self.shot_time = torch.zeros(num_worlds, device=device)
        self.land_time = torch.zeros(num_worlds, device=device)
        self.episode_time = torch.zeros(num_worlds, device=device)
        self.episode_steps = torch.zeros(num_worlds, dtype=torch.long, device=device)
        self.n_c, self.n_l, self.n_o = zp.clone(), zp.clone(), zp.clone()
        self.hits = z.clone()
        self.contact_prev = torch.zeros(num_worlds, len(CONTACT_KINDS), dtype=torch.bool, device=device)
        self.over = torch.zeros(num_worlds, dtype=torch.bool, device=device)
        self.fault = torch.zeros(num_worlds, num_players, dtype=torch.bool, device=device)
        self.reason = z.clone()
        self.relaunch = torch.zeros(num_worlds, dtype=torch.bool, device=device)
        self._players = torch.arange(num_players, device=device)

    # ------------------------------------------------------------------ resets

    def new_episode(self, worlds: Tensor, receiver: Tensor) -> None:
        """Clear everything for the worlds in the bool mask ``worlds``; the machine serves to ``receiver``."""
        w, wp = worlds, worlds.unsqueeze(-1)
        for name in ("n_c", "n_l", "n_o"):
            setattr(self, name, torch.where(wp, 0, getattr(self, name)))
        self.hits = torch.where(w, 0, self.hits)
        self.episode_time = torch.where(w, 0.0, self.episode_time)
        self.episode_steps = torch.where(w, 0, self.episode_steps)
        self.contact_prev = self.contact_prev & ~wp
        self.new_ball(worlds, receiver)

    def new_ball(self, worlds: Tensor, receiver: Tensor) -> None:
        """A machine launch toward ``receiver (N,)`` in the masked worlds: the receiver's counters reset."""
        w = worlds
        self.striker = torch.where(w, MACHINE, self.striker)
        self.target_side = torch.where(w, receiver, self.target_side)
        self.bounced = self.bounced & ~w
        self.landing_pos = torch.where(w.unsqueeze(-1), float("nan"), self.landing_pos)
        self.shot_time = torch.where(w, 0.0, self.shot_time)
        self.land_time = torch.where(w, 0.0, self.land_time)
        rec = (self._players == receiver.unsqueeze(-1)) & w.unsqueeze(-1)
        self.n_c = torch.where(rec, 0, self.n_c)
        self.n_l = torch.where(rec, 0, self.n_l)
        self.over = self.over & ~w
        self.fault = self.fault & ~w.unsqueeze(-1)
        self.reason = torch.where(w, 0, self.reason)
        self.relaunch = self.relaunch & ~w

    def fly_away(self, worlds: Tensor) -> None:
        """Task mode: the ball just launched in the masked worlds flies into the machine's half
        (``LaunchConfig.first_away_share``); the machine receives it, so it relaunches once the
        ball bounced there and touching it is the player's fault."""
        if self.p != 1:
            raise ValueError("a ball tossed away from the player exists in one-player task mode only")
        self.target_side = torch.where(worlds, 1, self.target_side)

    # ------------------------------------------------------------------ helpers

    def receiver(self) -> Tensor:
        """(N,) the player who must return the ball, or MACHINE when it flies to the machine's half."""
        return torch.where(self.target_side < self.p, self.target_side, MACHINE)

    def _onehot(self, who: Tensor, mask: Tensor) -> Tensor:
        return (self._players == who.unsqueeze(-1)) & mask.unsqueeze(-1)

    def end_point(self, mask: Tensor, who: Tensor, reason: str) -> None:
        """The point ends in the masked live worlds by a fault of ``who (N,)`` (MACHINE: relaunch)."""
        if not bool(mask.any()):  # the common case; skips a dozen tensor ops
            return
        m = mask & ~self.over & ~self.relaunch
        machine = m & (who == MACHINE)
        player = m & (who != MACHINE)
        self.relaunch = self.relaunch | machine
        self.over = self.over | player
        self.fault = self.fault | self._onehot(who, player)
        self.reason = torch.where(player, REASON[reason], self.reason)

    def missed_or_out(self, mask: Tensor, reason_if_out: str = "out") -> None:
        """A dead ball: the receiver's miss after a legal bounce, else the striker's fault."""
        if not bool(mask.any()):
            return
        self.end_point(mask & self.bounced, self.receiver(), "missed")
        self.end_point(mask & ~self.bounced, self.striker, reason_if_out)

    # ------------------------------------------------------------------ per step

    def live(self) -> Tensor:
        """(N,) worlds whose point is still being played this step."""
        return ~self.over & ~self.relaunch

    def process(self, contact: Tensor, contact_pos: Tensor, contact_substep: Tensor) -> StepEvents:
        """Replay one control step's ball contacts in time order and update the rally."""
        n, p = self.n, self.p
        dev = self.device
        ev = StepEvents(
            hit=torch.zeros(n, p, dtype=torch.bool, device=dev), stroke=torch.zeros(n, p, dtype=torch.bool, device=dev),
            hit_pos=torch.zeros(n, p, 3, device=dev),
            hit_time=torch.full((n, p), float("nan"), device=dev),
            returned=torch.zeros(n, p, dtype=torch.bool, device=dev),
            landed=torch.zeros(n, 2, dtype=torch.bool, device=dev), land_pos=torch.zeros(n, 3, device=dev),
            net=torch.zeros(n, dtype=torch.bool, device=dev), out=torch.zeros(n, dtype=torch.bool, device=dev),
            second_bounce=torch.zeros(n, dtype=torch.bool, device=dev), body=torch.zeros(n, p, dtype=torch.bool, device=dev),
            dropped=torch.zeros(n, dtype=torch.long, device=dev),
        )
        # a contact that started in the previous step and still holds at substep 0 is the same
        # touch (a bounce or hit straddling the step boundary, a ball resting on the racket)
        continued = self.contact_prev & (contact_substep == 0)
        self.contact_prev = contact.clone()
        active = contact & ~continued
        if p < 2:
            active[:, list(RACKET[p:])] = False
            active[:, list(BODY[p:])] = False
        k = active.shape[1]
        sub = torch.where(active, contact_substep, 1 << 20)
        order_key = sub * k + torch.arange(k, device=dev)
        order = torch.argsort(order_key, dim=1)
        slots = min(self.ep.max_events_per_step, k)
        ev.dropped = (active.sum(1) - slots).clamp_min(0)
        for i in range(slots):
            kind = order[:, i]
            valid = torch.gather(active, 1, kind.unsqueeze(1)).squeeze(1)
            if not bool(valid.any()):
                break
            pos = torch.gather(contact_pos, 1, kind.view(-1, 1, 1).expand(n, 1, 3)).squeeze(1)
            when = torch.gather(contact_substep, 1, kind.unsqueeze(1)).squeeze(1).to(self.shot_time.dtype)
            self._apply(kind, pos, when * self.substep_dt, valid & self.live(), ev)
        return ev

    def _apply(self, kind: Tensor, pos: Tensor, t_in_step: Tensor, valid: Tensor, ev: StepEvents) -> None:
        ep, court = self.ep, self.court
        # ---- racket hits
        for q in range(self.p):
            hit = valid & (kind == RACKET[q])
            if not bool(hit.any()):
                continue
            qv = torch.full_like(self.striker, q)
            ev.hit[:, q] |= hit
            ev.hit_pos[:, q] = torch.where(hit.unsqueeze(-1), pos, ev.hit_pos[:, q])
            ev.hit_time[:, q] = torch.where(hit, self.episode_time + t_in_step, ev.hit_time[:, q])
            self.n_c[:, q] += hit.long()
            mine = hit & (self.target_side == q)
            wrong = hit & (self.target_side != q) & (self.striker != q)
            self.end_point(wrong, qv, "wrong_player")
            if ep.volley_is_fault:
                self.end_point(mine & ~self.bounced, qv, "volley")
            ok = mine & self.live()
            ev.stroke[:, q] |= ok
            self.striker = torch.where(ok, q, self.striker)
            self.target_side = torch.where(ok, 1 - q, self.target_side)
            self.bounced = self.bounced & ~ok
            self.landing_pos = torch.where(ok.unsqueeze(-1), float("nan"), self.landing_pos)
            self.shot_time = torch.where(ok, -t_in_step, self.shot_time)
            self.hits += ok.long()
            if self.p == 2:
                o = 1 - q
                self.n_c[:, o] = torch.where(ok, 0, self.n_c[:, o])
                self.n_l[:, o] = torch.where(ok, 0, self.n_l[:, o])
        # ---- landings (surface) and the floor around the table
        land = valid & (kind == SURFACE)
        floor = valid & (kind == FLOOR)
        if bool((land | floor).any()):
            side = (pos[:, 0] > 0).long()
            first_land = (land | floor) & ~(ev.landed.any(-1))
            ev.land_pos = torch.where(first_land.unsqueeze(-1), pos, ev.land_pos)
            ev.landed |= (land | floor).unsqueeze(-1) & (torch.arange(2, device=self.device) == side.unsqueeze(-1))
            inside = land & in_half(court, pos, side, ep.in_bounds_margin)
            good = inside & (side == self.target_side)
            legal = good & ~self.bounced
            second = good & self.bounced
            own = inside & (side != self.target_side)
            outside = (land & ~inside) | floor
            by_player = self.striker >= 0
            credit = self._onehot(self.striker, legal & by_player)
            self.n_l += credit.long() + self._onehot(self.striker, second & by_player).long()
            self.n_o += credit.long()
            ev.returned |= credit
            self.landing_pos = torch.where(legal.unsqueeze(-1), pos, self.landing_pos)
            self.land_time = torch.where(legal, -t_in_step, self.land_time)
            self.bounced = self.bounced | legal
            ev.second_bounce |= second
            ev.out |= outside & ~self.bounced
            self.end_point(second, self.receiver(), "missed")
            self.end_point(own & self.bounced, self.receiver(), "missed")
            self.end_point(own & ~self.bounced, self.striker, "own_side")
            self.missed_or_out(outside)
        # ---- net and bodies
        ev.net |= valid & (kind == NET)
        for q in range(self.p):
            touch = valid & (kind == BODY[q])
            ev.body[:, q] |= touch
            self.end_point(touch, torch.full_like(self.striker, q), "body")
