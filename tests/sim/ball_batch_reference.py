"""The batched ball world's stepping as it was before the broadphase (every candidate contact
tested every physics step, rackets integrated in ``qpos``): the reference the fast stepping must
equal bit for bit."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from lma_core.sim.backend import contact_kind
from lma_core.sim.ball_batch import BatchedBallBackend, _bounce, interp
from lma_core.skeleton.rotations import axis_angle_to_quat, quat_mul, quat_normalize, quat_rotate


class ReferenceBallBackend(BatchedBallBackend):
    """:class:`BatchedBallBackend` with the original, unoptimised ``step``."""

    def step(self, ctrl: Tensor | None) -> None:
        """One control step: ``index.n_substeps`` physics steps of every world."""
        del ctrl
        self._contact.zero_()
        self._cpos.zero_()
        self._csub.fill_(-1)
        for s in range(self.index.n_substeps):
            self._substep(s)
            if self.trace is not None:
                self.trace.append([float(self.time[0]) + (s + 1) * self.dt, *self.qpos[0, self._bq[:3]].tolist()])
        self.time += self.dt * self.index.n_substeps
        self._unstable = ~torch.isfinite(self.qpos).all(-1) | ~torch.isfinite(self.qvel).all(-1)

    def _substep(self, s: int) -> None:
        dt, r = self.dt, self.r
        p = self.qpos[:, self._bq[:3]]
        v = self.qvel[:, self._bv[:3]]
        acc = self.gravity - self.drag * v.norm(dim=-1, keepdim=True) * v
        v = v + acc * dt
        seg = v * dt
        inf = torch.full_like(p[:, 0], math.inf)
        best_t, best_kind = inf.clone(), torch.full_like(inf, -1, dtype=torch.long)
        best_n = torch.zeros_like(p)
        best_vobs = torch.zeros_like(p)

        def consider(t: Tensor, ok: Tensor, kind: int | Tensor, normal: Tensor, v_obs: Tensor | None = None) -> None:
            nonlocal best_t, best_kind, best_n, best_vobs
            better = ok & (t < best_t)
            best_t = torch.where(better, t, best_t)
            best_kind = torch.where(better, torch.as_tensor(kind), best_kind)
            best_n = torch.where(better.unsqueeze(-1), normal, best_n)
            if v_obs is not None:
                best_vobs = torch.where(better.unsqueeze(-1), v_obs, best_vobs)
            else:
                best_vobs = torch.where(better.unsqueeze(-1), 0.0, best_vobs)

        up = torch.tensor([0.0, 0.0, 1.0], dtype=p.dtype).expand_as(p)
        # horizontal planes: the table top (bounded) and the floor/court (unbounded)
        for height, kind, bounded in ((self.top + r, "surface", True), (r, "floor", False)) if self.table else ((r, "surface", False),):
            t = (p[:, 2] - height) / (-seg[:, 2]).clamp_min(1e-12)
            ok = (p[:, 2] >= height - 1e-9) & (seg[:, 2] < 0) & (t <= 1)
            if bounded:
                at = p + t.clamp(0, 1).unsqueeze(-1) * seg
                ok &= (at[:, 0].abs() <= self.hl) & (at[:, 1].abs() <= self.hw)
            consider(t.clamp_min(0), ok, self._kind[kind], up)
        # the net: two vertical faces x = +-(half thickness + r), bounded in y and z
        for side in (-1.0, 1.0):
            face = side * (self.net_t + r)
            t = (face - p[:, 0]) / seg[:, 0].where(seg[:, 0].abs() > 1e-12, torch.full_like(seg[:, 0], 1e-12))
            ok = (side * (p[:, 0] - face) >= -1e-9) & (side * seg[:, 0] < 0) & (t <= 1)
            at = p + t.clamp(0, 1).unsqueeze(-1) * seg
            ok &= (at[:, 1].abs() <= self.net_w) & (at[:, 2] >= self.top) & (at[:, 2] <= self.top + self.net_h + r)
            nrm = torch.tensor([side, 0.0, 0.0], dtype=p.dtype).expand_as(p)
            consider(t.clamp_min(0), ok, self._kind["net"], nrm)
        # rackets: the face disc of each, moving with its own velocity over the step
        for q in range(self.num_players):
            c = self.qpos[:, self._rq[q][:3]]
            rq = self.qpos[:, self._rq[q][3:7]]
            lin = self.qvel[:, self._rv[q][:3]]
            ang_b = self.qvel[:, self._rv[q][3:6]]
            n = quat_rotate(rq, up)
            rel0 = p - c
            rel_seg = seg - lin * dt
            d0 = (rel0 * n).sum(-1)
            d1 = d0 + (rel_seg * n).sum(-1)
            reach = r + self.face_t
            side = torch.where(d0 >= 0, 1.0, -1.0).to(p.dtype)
            closing = side * (d1 - d0) < 0
            inside = d0.abs() < reach
            t = torch.where(inside, torch.zeros_like(d0), (d0 - side * reach) / (d0 - d1).where((d0 - d1).abs() > 1e-12, torch.full_like(d0, 1e-12)))
            ok = closing & (t >= 0) & (t <= 1)
            at = rel0 + t.clamp(0, 1).unsqueeze(-1) * rel_seg
            radial = at - (at * n).sum(-1, keepdim=True) * n
            ok &= radial.norm(dim=-1) <= self.face_r
            w_world = quat_rotate(rq, ang_b)
            v_point = lin + torch.cross(w_world, at - (at * n).sum(-1, keepdim=True) * n, dim=-1)
            consider(t, ok, contact_kind(f"racket_{q}"), side.unsqueeze(-1) * n, v_point)

        hit = best_kind >= 0
        t = torch.where(hit, best_t, torch.ones_like(best_t)).clamp(0, 1).unsqueeze(-1)
        p_c = p + t * seg
        v_new = v
        if bool(hit.any()):
            v_rel = v - best_vobs
            speed_n = (v_rel * best_n).sum(-1).abs()
            e = torch.zeros_like(best_t)
            mu = torch.zeros_like(best_t)
            is_racket = torch.zeros_like(hit)
            for q in range(self.num_players):
                is_racket |= best_kind == contact_kind(f"racket_{q}")
            for name, mask in [(nm, best_kind == k) for nm, k in self._kind.items()] + [("racket", is_racket)]:
                if bool(mask.any()):
                    e = torch.where(mask, interp(speed_n, *self._tables[name]), e)
                    mu = torch.where(mask, self.contacts.friction[name], mu)
            approaching = (v_rel * best_n).sum(-1) < 0
            bounced = best_vobs + _bounce(v_rel, best_n, e.unsqueeze(-1), mu.unsqueeze(-1))
            use = hit & approaching
            v_new = torch.where(use.unsqueeze(-1), bounced, v)
            kinds = best_kind.clamp_min(0)
            rows = hit.nonzero().squeeze(-1)
            first = self._csub[rows, kinds[rows]] < 0
            rows = rows[first]
            self._contact[rows, kinds[rows]] = True
            self._cpos[rows, kinds[rows]] = p_c[rows]
            self._csub[rows, kinds[rows]] = s
        p_end = torch.where(hit.unsqueeze(-1), p_c + v_new * dt * (1 - t), p + seg)
        self.qpos[:, self._bq[:3]] = p_end
        self.qvel[:, self._bv[:3]] = v_new
        # rackets move along their own velocities (free bodies, gravity compensated)
        for q in range(self.num_players):
            cq, cv = self._rq[q], self._rv[q]
            self.qpos[:, cq[:3]] = self.qpos[:, cq[:3]] + self.qvel[:, cv[:3]] * dt
            turn = axis_angle_to_quat(self.qvel[:, cv[3:6]] * dt)
            self.qpos[:, cq[3:7]] = quat_normalize(quat_mul(self.qpos[:, cq[3:7]], turn))

