"""Stage 2's object pose from the camera: the segmented depth points registered to the shape.

The object's shape is known to the student (its goal cloud is the shape in the target
orientation); what the camera adds is where the object is and how it is turned. A partial,
noisy view of a convex shape defeats the stage-1 estimate (principal frames of the two
clouds, then point-to-point ICP): the visible side moves the centroid and the axes, and the
nearest-neighbour objective slides along the surface (docs/tasks/visual-dexterity.md §4).
Here the observed points are fitted to the shape's exact surface instead: every shape is a
union of convex parts, each an intersection of half-spaces, so the distance of a point to
the surface is, to first order, the largest of its face-plane distances (the part's signed
distance bound, :meth:`~dexrl.models.objects.ObjectPart.signed_distance_bound`), its
gradient that face's normal. Minimising the squared distances of the points in the object's
frame over the pose is then a point-to-plane Gauss–Newton problem (6 unknowns per
candidate), solved from many starting rotations at once, the best kept by the mean residual.

Written here because no library registers a batch of partial clouds against a batch of
known convex-compound shapes in torch: Open3D (not a dependency) and trimesh register one
pair of clouds at a time, on the CPU in NumPy, against sampled points rather than faces.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from dexrl.models.objects import ObjectShape
from dexrl.tasks.rotations import quat_matrix, rotvec_matrix

TRUNCATE = 0.01
"""Residual (m) beyond which a point is an outlier: left out of the fit and its score
counted at this value (a stray point of the table or a finger the segmentation kept)."""


class ShapeFit:
    """The pose (R, t: object frame → world, ``p = R x + t``) of each world's object from
    the points the camera sees of it, for shapes ``shapes`` (all the env's, indexed as its
    worlds' shape ids).

    ``fit(points, counts, shape, scale, prev)`` → (R [B, 3, 3], t [B, 3], residual [B]):
    ``starts`` rotations per world (the previous step's fit and ``starts // 4`` small turns of
    it when ``prev`` is given for that world, uniform random ones for the rest), each with the
    translation at the points' centroid, take ``steps`` Gauss–Newton steps; then ``rounds``
    times the best eighth is kept and turned by ever smaller random rotations (σ 0.25 rad,
    × 0.7 each round), two steps each. The residual is the mean distance of the points to
    the fitted surface (each at most :data:`TRUNCATE`): about the depth noise when the fit
    is right. A world without points returns its ``prev`` (the identity and the zero
    translation without one) and residual ``inf``.
    """

    def __init__(self, shapes: Sequence[ObjectShape], *, starts: int = 64, rounds: int = 3,
                 steps: int = 3, seed: int = 0, device="cpu") -> None:  # fmt: skip
        if starts < 8 or rounds < 0 or steps < 1:
            raise ValueError(f"starts must be >= 8, rounds >= 0 and steps >= 1, got {starts}, "
                             f"{rounds} and {steps}")  # fmt: skip
        self.starts, self.rounds, self.steps = int(starts), int(rounds), int(steps)
        dev = torch.device(device)
        # per shape [parts, faces, 4]: (normal, offset) per face; a part with fewer faces than
        # the shape's largest repeats its first face, which changes no maximum
        self.planes = []
        for s in shapes:
            faces = max(len(p.halfspaces[1]) for p in s.parts)
            pl = torch.zeros((len(s.parts), faces, 4))
            for j, part in enumerate(s.parts):
                n, off = part.halfspaces
                face = torch.cat((torch.as_tensor(n), torch.as_tensor(off)[:, None]), -1).float()
                pl[j, : len(off)] = face
                pl[j, len(off) :] = face[0]
            self.planes.append(pl.to(dev))
        self.gen = torch.Generator(device=dev).manual_seed(int(seed))
        self.device = dev

    def distance(self, x: torch.Tensor, shape: torch.Tensor, scale: torch.Tensor):
        """Object-frame points x [B, K, n, 3] of shapes ``shape`` [B] at scales ``scale``
        [B] → (signed distance bound [B, K, n], its face's unit normal [B, K, n, 3])."""
        dist = torch.empty(x.shape[:-1], dtype=x.dtype, device=x.device)
        normal = torch.empty_like(x)
        xs = x / scale[:, None, None, None]
        # one shape at a time: the shapes' face counts differ by 50× (6 to 320), and padding
        # every world to the largest would cost as much
        for u in torch.unique(shape).tolist():
            idx = (shape == u).nonzero().flatten()
            pl = self.planes[u]  # [parts, faces, 4]
            d = torch.einsum("bknj,pfj->bknpf", xs[idx], pl[..., :3]) - pl[..., 3]
            per_part, face = d.max(-1)  # [b, K, n, parts]
            best, part = per_part.min(-1)
            f = torch.take_along_dim(face, part[..., None], -1)[..., 0]
            dist[idx] = best * scale[idx, None, None]
            normal[idx] = pl[part, f, :3]
        return dist, normal

    def _refine(self, pts, shape, scale, rot, t, steps):
        """Gauss–Newton steps of the point-to-plane fit: rot [B, K, 3, 3], t [B, K, 3]."""
        for _ in range(steps):
            x = (pts[:, None] - t[:, :, None]) @ rot  # Rᵀ (p − t), [B, K, n, 3]
            r, n = self.distance(x, shape, scale)
            w = (r.abs() < TRUNCATE).to(r.dtype)
            jac = torch.cat((torch.linalg.cross(x, n, dim=-1), n), -1)  # [B, K, n, 6]
            a = (jac * w[..., None]).transpose(-1, -2) @ jac
            # Levenberg–Marquardt damping, relative to the system's scale: a view that leaves
            # a motion unseen (a flat side, all points repeated) makes ``a`` singular
            a = a + torch.diag_embed(1e-4 * a.diagonal(dim1=-2, dim2=-1) + 1e-10)
            b = -(jac * (w * r)[..., None]).sum(-2)
            xi, info = torch.linalg.solve_ex(a, b[..., None])
            xi = torch.where((info == 0)[..., None] & xi[..., 0].isfinite(), xi[..., 0], 0.0)
            # the object-frame points move to Q x + δ: R ← R Qᵀ, t ← t − R δ (R the new one)
            rot = rot @ rotvec_matrix(xi[..., :3]).transpose(-1, -2)
            t = t - (rot @ xi[..., 3:, None])[..., 0]
        return rot, t

    def _score(self, pts, shape, scale, rot, t):
        x = (pts[:, None] - t[:, :, None]) @ rot
        return self.distance(x, shape, scale)[0].abs().clamp(max=TRUNCATE).mean(-1)

    def _random(self, shape: tuple[int, ...]) -> torch.Tensor:
        # normalised Gaussian quaternions: uniform on SO(3), in any batch shape
        q = torch.randn((*shape, 4), generator=self.gen, device=self.device)
        return quat_matrix(q / q.norm(dim=-1, keepdim=True))

    def _turn(self, rot: torch.Tensor, sigma: float) -> torch.Tensor:
        v = sigma * torch.randn((*rot.shape[:-2], 3), generator=self.gen, device=self.device)
        return rotvec_matrix(v) @ rot

    @torch.no_grad()
    def fit(self, points: torch.Tensor, counts: torch.Tensor, shape: torch.Tensor,
            scale: torch.Tensor, prev: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None):  # fmt: skip
        """``points`` [B, n, 3] (world; a world with fewer distinct points repeats them),
        ``counts`` [B] (0: none seen), ``prev`` (R [B, 3, 3], t [B, 3], valid [B] bool) or
        None. See the class."""
        bsz, k = points.shape[0], self.starts
        rot = self._random((bsz, k))
        t = points.mean(1)[:, None].expand(bsz, k, 3).clone()
        if prev is not None:
            p_rot, p_t, valid = prev
            near = 1 + k // 4
            seeded = torch.cat((p_rot[:, None], self._turn(p_rot[:, None].expand(-1, near - 1,
                                                                                  3, 3), 0.25)), 1)  # fmt: skip
            v = valid[:, None, None, None]
            rot = torch.cat((torch.where(v, seeded, rot[:, :near]), rot[:, near:]), 1)
        rot, t = self._refine(points, shape, scale, rot, t, self.steps)
        score = self._score(points, shape, scale, rot, t)
        sigma, keep = 0.5, max(1, k // 8)
        for _ in range(self.rounds):
            idx = score.argsort(-1)[:, :keep]
            e_rot = torch.take_along_dim(rot, idx[..., None, None], 1)
            e_t = torch.take_along_dim(t, idx[..., None], 1)
            rep = k // keep
            n_rot = self._turn(e_rot.repeat(1, rep, 1, 1), sigma)
            n_rot, n_t = self._refine(points, shape, scale, n_rot, e_t.repeat(1, rep, 1), 2)
            n_score = self._score(points, shape, scale, n_rot, n_t)
            rot, t = torch.cat((e_rot, n_rot), 1), torch.cat((e_t, n_t), 1)
            score = torch.cat((torch.take_along_dim(score, idx, 1), n_score), 1)
            sigma *= 0.7
        best = score.argmin(-1)
        b = torch.arange(bsz, device=points.device)
        out_rot, out_t, res = rot[b, best], t[b, best], score[b, best]
        none = counts == 0
        if bool(none.any()):
            if prev is not None:
                fallback_rot, fallback_t = prev[0], prev[1]
            else:
                fallback_rot = torch.eye(3, device=points.device).expand(bsz, 3, 3)
                fallback_t = torch.zeros_like(out_t)
            out_rot = torch.where(none[:, None, None], fallback_rot, out_rot)
            out_t = torch.where(none[:, None], fallback_t, out_t)
            res = torch.where(none, torch.full_like(res, float("inf")), res)
        return out_rot, out_t, res
