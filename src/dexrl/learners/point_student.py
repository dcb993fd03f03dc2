"""A point-cloud student for rsl_rl: a PointNet encoder, then rsl_rl's RNN and MLP head.

Visual Dexterity's student reads a point cloud (the scene's points ∪ the goal's) and its
joint encoders, and runs a sparse 3-D convolution network (MinkowskiEngine) into a GRU. That
engine does not install today; a PointNet (Qi et al., 2017: a shared per-point MLP, then a
max over the points) is the point network the paper's text allows, and it is a few lines of
torch. The class plugs into rsl_rl's model interface (``class_name`` resolves
``"dexrl.learners.point_student:PointRNNModel"``), so that rsl_rl's ``Distillation`` trains
it by DAgger with truncated BPTT, and rsl_rl's RNN and MLP do the rest: no loop is written
here.

With ``pose_label_group`` the point feature also feeds an auxiliary pose head, a small MLP
regressing a privileged label of the object's pose against the goal's (the env's
``pose_label`` group) that the loss adds to behaviour cloning (rsl-distill ``pose_weight``):
the point network is told directly what to read from the cloud, where behaviour cloning
alone left it on a plateau (docs/tasks/visual-dexterity.md, trials S6 and S8). The head
does not act: at deployment its output is unused.

``obs_groups[obs_set]`` must list the point group first (a flat [.., P·C] tensor of P points
with C values each: x, y, z and a source id, :mod:`dexrl.tasks.visual_points`), then the
other groups (proprioception), which are normalised as rsl_rl does. The latent fed to the RNN
is [point feature, normalised proprioception].

The student says "done" through one more output, an auxiliary head that regresses the
orientation error: the teacher does not act on it, so the teacher is wrapped
(:class:`MLPTeacherWithErrorLabel`) to label it with tol − error (rad), which the env gives
as the privileged ``aux`` group. The student's last output is thus its estimate of tol −
error, and the env reads it as the done action: positive when it believes the object is
within the tolerance.
"""

from __future__ import annotations

import torch
from rsl_rl.models import MLPModel, RNNModel
from rsl_rl.modules import EmpiricalNormalization
from torch import nn

POOLINGS = ("max", "per-source")


class PointEncoder(nn.Module):
    """PointNet: a shared MLP over the points (x, y, z, one-hot source), then a max pool.

    With ``normalize`` the coordinates are standardised per axis by running statistics over
    all points seen in training (:meth:`update_normalization`) before the MLP. A hand's
    workspace is a few centimetres: raw coordinates of ~0.03 m against a one-hot of 1 and
    the biases leave the first layer's outputs nearly the same at every point, so that the
    max pool carries almost no geometry, and Adam's steps of ~lr per weight take ~10⁴
    updates to scale them up (trial S5: a student without points reached the same loss as
    one with them).

    ``pooling`` "max" pools all points together (PointNet); "per-source" pools the points of
    each source separately and concatenates the maxima, so that the object's and the goal's
    shapes do not compete with the hand's points for every feature's maximum.

    With ``centre_sources`` each source's points are taken about their own centroid before
    the MLP, and each source's centroid and second moments (the 6 entries of its covariance)
    are appended to the pooled feature, standardised by running statistics. The shape
    features then no longer depend on where the object is, so that the object's and the
    goal's clouds, the same shape in two orientations, give directly comparable features;
    the moments' principal axes turn with the object (a hand-made cue that a max pool does
    not compute: a plain PointNet read the object's position from its cloud and not its
    rotation against the goal, ``bench/probe_point_pose.py``).

    With ``goal_rotation`` the 9 entries of a classical estimate of the object's rotation
    against the goal are appended: :func:`principal_frames` of the object's points (source
    1) and of the goal's (source 2), ``F_object · F_goalᵀ``. A learned PointNet did not read
    this rotation from the clouds (held-out error 0.76–0.85 of the label's variance, the
    probe); this estimate is within 0.2 rad of it in 78 % of the probe's frames, and off by
    a flip of principal axes in most of the rest, which a network can learn to distrust. It
    needs the object's points apart from the scene's (stage 1's synthetic clouds). With
    ``goal_icp`` = k ≥ 1 that estimate is refined (:func:`refine_goal_rotation`): the sign
    flip of the principal frame whose turned goal cloud fits the object's best, then k ICP
    steps."""

    def __init__(self, point_dim: int, num_sources: int, features: tuple[int, ...],
                 normalize: bool = True, pooling: str = "max",
                 centre_sources: bool = False, goal_rotation: bool = False,
                 goal_icp: int = 0) -> None:  # fmt: skip
        super().__init__()
        if pooling not in POOLINGS:
            raise ValueError(f"point pooling must be one of {POOLINGS}, got '{pooling}'")
        self.point_dim, self.num_sources, self.pooling = point_dim, num_sources, pooling
        self.centre_sources = bool(centre_sources)
        layers, d = [], 3 + num_sources
        for f in features:
            layers += [nn.Linear(d, f), nn.LayerNorm(f), nn.ReLU()]
            d = f
        self.mlp = nn.Sequential(*layers)
        stats = 9 * num_sources if self.centre_sources else 0
        self.goal_rotation = bool(goal_rotation)
        self.goal_icp = int(goal_icp)
        # where the object's and the goal's points lie (:func:`source_blocks`): static, so
        # that a traced export slices them without data-dependent code; set from the env's
        # observation when the model is built, or from the first batch
        self.goal_blocks: tuple[int, int, int, int] | None = None
        if self.goal_icp < 0 or (self.goal_icp and not self.goal_rotation):
            raise ValueError(f"goal_icp must be 0, or >= 1 with goal_rotation, got {goal_icp} "
                             f"(goal_rotation={self.goal_rotation})")  # fmt: skip
        if self.goal_rotation and num_sources < 3:
            raise ValueError(f"goal_rotation needs the object's and the goal's sources (1 and "
                             f"2), got {num_sources} sources")  # fmt: skip
        self.out_dim = d * (num_sources if pooling == "per-source" else 1) + stats
        self.out_dim += 9 if self.goal_rotation else 0
        # eps well below the coordinates' spread (rsl_rl's default 1e-2 m is a third of it)
        self.xyz_normalizer = EmpiricalNormalization(3, eps=1e-5) if normalize else nn.Identity()
        if self.centre_sources:
            # the statistics arrive in units of the workspace (:func:`moment_stats`), so that the
            # default eps does not dwarf a spread that training has barely sampled
            self.stats_normalizer = EmpiricalNormalization(stats)

    def split(self, flat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """[.., P·point_dim] → the points' xyz [.., P, 3] and their source ids [.., P]."""
        pts = flat.reshape(*flat.shape[:-1], -1, self.point_dim)
        return pts[..., :3], pts[..., 3].round().long().clamp(0, self.num_sources - 1)

    def forward(self, flat: torch.Tensor) -> torch.Tensor:
        xyz, src = self.split(flat)
        xyz_raw = xyz
        onehot = nn.functional.one_hot(src, self.num_sources).to(xyz.dtype)
        if self.centre_sources or self.goal_rotation:
            n, centroid, centred, cov = source_moments(xyz, onehot)
        if self.centre_sources:
            xyz = centred
        feats = self.mlp(torch.cat((self.xyz_normalizer(xyz), onehot), -1))
        if self.pooling == "max":
            pooled = feats.amax(-2)
        else:
            # one max per source (hand, scene or object, goal), concatenated; the features
            # are ≥ 0 (ReLU), so a source without points pools to 0
            out = feats.new_zeros(*feats.shape[:-2], self.num_sources, feats.shape[-1])
            idx = src[..., None].expand_as(feats)
            pooled = out.scatter_reduce(-2, idx, feats, reduce="amax").flatten(-2)
        if self.centre_sources:
            pooled = torch.cat((pooled, self.stats_normalizer(moment_stats(centroid, cov))), -1)
        if self.goal_rotation:
            frames = _frames(onehot, n, centred, cov)
            rel = object_to_goal(frames)
            if self.goal_icp:
                if self.goal_blocks is None:  # a standalone encoder: the first batch's layout
                    self.goal_blocks = source_blocks(src)
                if self.goal_blocks is not None:
                    s1, n1, s2, n2 = self.goal_blocks
                    rel = refine_goal_rotation(xyz_raw[..., s1 : s1 + n1, :],
                                               xyz_raw[..., s2 : s2 + n2, :], frames,
                                               self.goal_icp)  # fmt: skip
            self.last_goal_rotation = rel  # the estimate of this pass (a done rule reads it)
            pooled = torch.cat((pooled, rel.flatten(-2)), -1)
        return pooled

    def update_normalization(self, flat: torch.Tensor) -> None:
        """Running per-axis statistics of the coordinates of ``flat``'s points (about their
        source's centroid with ``centre_sources``, which also updates the statistics of the
        sources' centroids and moments)."""
        xyz, src = self.split(flat)
        if self.centre_sources:
            onehot = nn.functional.one_hot(src, self.num_sources).to(xyz.dtype)
            _, centroid, xyz, cov = source_moments(xyz, onehot)
            stats = moment_stats(centroid, cov)
            self.stats_normalizer.update(stats.reshape(-1, stats.shape[-1]))
        if isinstance(self.xyz_normalizer, EmpiricalNormalization):
            self.xyz_normalizer.update(xyz.reshape(-1, 3))


def source_moments(xyz: torch.Tensor, onehot: torch.Tensor):
    """Each source's point count [.., S], centroid [.., S, 3], its points about their own
    source's centroid [.., P, 3] and each source's covariance [.., S, 3, 3] (0 for a source
    without points), from the points [.., P, 3] and their one-hot sources [.., P, S]."""
    n = onehot.sum(-2)
    count = n.clamp(min=1.0)[..., None]  # [.., S, 1]
    centroid = onehot.transpose(-1, -2) @ xyz / count
    centred = xyz - onehot @ centroid
    cov = torch.einsum("...ps,...pi,...pj->...sij", onehot, centred, centred) / count[..., None]
    return n, centroid, centred, cov


def moment_stats(centroid: torch.Tensor, cov: torch.Tensor) -> torch.Tensor:
    """[.., 9·S]: each source's centroid (in units of 5 cm) and the 6 entries of its
    covariance (in units of (2 cm)²), of order 1 in a hand's workspace."""
    iu = torch.triu_indices(3, 3)
    return torch.cat((centroid / 0.05, cov[..., iu[0], iu[1]] / 0.02**2), -1).flatten(-2)


def principal_frames(xyz: torch.Tensor, src: torch.Tensor, num_sources: int) -> torch.Tensor:
    """[.., S, 3, 3]: each source's principal axes (the columns, largest spread first), each
    pointed where its points' third moment along it is positive, the third axis the cross
    product of the first two (a rotation). A rigid motion of a source's points turns its
    frame with them, so that two clouds of one asymmetric shape give their relative rotation
    as ``F_a · F_bᵀ``. Close second moments (a near-symmetric shape) make the axes unstable,
    and third moments near 0 their signs. A source without points gives the identity.

    Written here because no library computes a batched, sign-fixed PCA frame per labelled
    point subset; no gradient flows (the points are observations)."""
    onehot = nn.functional.one_hot(src, num_sources).to(xyz.dtype)  # [.., P, S]
    n, _, centred, cov = source_moments(xyz, onehot)
    return _frames(onehot, n, centred, cov)


def object_to_goal(frames: torch.Tensor) -> torch.Tensor:
    """[.., 3, 3]: the rotation of the object's cloud (source 1) against the goal's (source 2),
    ``F_object · F_goalᵀ``, from :func:`principal_frames` [.., S, 3, 3]."""
    return frames[..., 1, :, :] @ frames[..., 2, :, :].transpose(-1, -2)


_D2 = torch.tensor([[1.0, 1.0, 1.0], [-1.0, 1.0, -1.0], [1.0, -1.0, -1.0], [-1.0, -1.0, 1.0]])
"""The principal frame's four proper sign flips (first axis, second axis, their product)."""


def source_blocks(src: torch.Tensor) -> tuple[int, int, int, int] | None:
    """(start, count) of the object's points (source 1) and of the goal's (source 2) when
    each is one contiguous block at the same place in every frame of ``src`` [.., P] (stage
    1's synthetic clouds: hand, object, goal), else None."""
    flat = src.reshape(-1, src.shape[-1])
    if flat.shape[0] == 0 or not bool((flat == flat[:1]).all()):
        return None
    out = []
    for k in (1, 2):
        idx = (flat[0] == k).nonzero().flatten()
        if idx.numel() == 0 or int(idx[-1] - idx[0]) + 1 != idx.numel():
            return None
        out += [int(idx[0]), int(idx.numel())]
    return out[0], out[1], out[2], out[3]


@torch.no_grad()
def refine_goal_rotation(obj: torch.Tensor, goal: torch.Tensor, frames: torch.Tensor,
                         iterations: int) -> torch.Tensor:  # fmt: skip
    """[.., 3, 3]: the rotation R of the object's cloud ``obj`` [.., n1, 3] against the
    goal's ``goal`` [.., n2, 3], x ≈ R·y about their centroids, refined from the principal
    frames ``frames`` [.., S, 3, 3] (:func:`principal_frames`; source 1 the object's, 2 the
    goal's): of the four sign flips of the object's frame, the one whose turned goal cloud
    lies closest to the object's (the mean distance from each object point to its nearest
    goal point) is kept, then ``iterations`` steps of point-to-point ICP (the nearest goal
    point of each object point, then the Kabsch fit of those pairs by SVD). It needs no
    correspondence between the two clouds, only the object's points apart from the scene's.
    The flips repair the principal frames' sign errors (a third moment near 0, whose sign
    the noise decides); ICP what is left (noise, axes turned about each other where two
    second moments are close).

    Written here because no library offers a batched, torch-native ICP over labelled point
    subsets (Open3D and trimesh register one pair of clouds at a time, on the CPU in NumPy)."""
    lead = obj.shape[:-2]
    x = obj.reshape(-1, *obj.shape[-2:])
    y = goal.reshape(-1, *goal.shape[-2:])
    x, y = x - x.mean(-2, keepdim=True), y - y.mean(-2, keepdim=True)
    f = frames.reshape(-1, *frames.shape[-3:])
    flips = _D2.to(dtype=obj.dtype, device=obj.device)
    cand = (f[:, None, 1] * flips[None, :, None, :]) @ f[:, None, 2].transpose(-1, -2)  # [B,4,3,3]
    turned = y[:, None] @ cand.transpose(-1, -2)  # R·y for each candidate, [B, 4, n2, 3]
    # each object point's distance to its nearest turned goal point, averaged: [B, 4]
    score = torch.cdist(x[:, None].expand(-1, 4, -1, -1), turned).amin(-1).mean(-1)
    best = score.argmin(-1)[:, None, None, None].expand(-1, 1, 3, 3)
    r = cand.gather(1, best)[:, 0]
    for _ in range(iterations):
        near = torch.cdist(x, y @ r.transpose(-1, -2)).argmin(-1)  # [B, n1]
        match = torch.take_along_dim(y, near[..., None], dim=-2)
        h = match.transpose(-1, -2) @ x  # Σ y xᵀ = U·S·Vᵀ; R = V·diag(1, 1, d)·Uᵀ
        u, _, vt = torch.linalg.svd(h)
        d = torch.det(vt.transpose(-1, -2) @ u.transpose(-1, -2))
        fix = torch.stack((torch.ones_like(d), torch.ones_like(d), d), -1)
        r = vt.transpose(-1, -2) @ (fix[..., None] * u.transpose(-1, -2))
    return r.reshape(*lead, 3, 3)


@torch.no_grad()
def _frames(onehot, n, centred, cov) -> torch.Tensor:
    """:func:`principal_frames` from the sources' moments (:func:`source_moments`)."""
    eye = torch.eye(3, dtype=cov.dtype, device=cov.device)
    _, vec = torch.linalg.eigh(cov + 1e-12 * eye)  # ascending eigenvalues
    vec = vec.flip(-1)  # largest first
    proj = torch.einsum("...pi,...sik->...psk", centred, vec)  # [.., P, S, 3]
    third = torch.einsum("...ps,...psk->...sk", onehot, proj**3)
    sign = torch.where(third < 0, -1.0, 1.0).to(cov.dtype)
    vec = vec * sign[..., None, :]
    e3 = torch.linalg.cross(vec[..., 0], vec[..., 1], dim=-1)
    frames = torch.stack((vec[..., 0], vec[..., 1], e3), -1)
    return torch.where((n == 0)[..., None, None], eye, frames)


DONE_RULES = ("learned", "estimate", "both")
"""How a point student with a done output decides "done" when it acts: "learned" (the paper:
its done head's sign), "estimate" (its point network's estimate of the rotation against the
goal is below ``done_angle``), "both" (the two agree)."""


def rotation_angle(r: torch.Tensor) -> torch.Tensor:
    """[..]: the angle (rad) of rotation matrices ``r`` [.., 3, 3]."""
    tr = r.diagonal(dim1=-2, dim2=-1).sum(-1)
    return torch.acos(((tr - 1.0) / 2.0).clamp(-1.0, 1.0))


def apply_done_rule(
    out: torch.Tensor,
    rel: torch.Tensor,
    rule: str,
    angle: float,
    approach_angle: float = 0.0,
    approach_scale: float = 1.0,
) -> torch.Tensor:
    """``out`` [N, A] with its last entry (the done action) replaced by ±1 under ``rule``
    (:data:`DONE_RULES`; "learned" leaves it), from the point network's rotation estimate
    ``rel`` [N, 3, 3]; with ``approach_angle`` > 0, the joint entries of the worlds whose
    estimate is below it are clipped to [−1, 1] and scaled by ``approach_scale``.

    A labelled departure from the paper, whose student says done by its learned head alone:
    the students here reach their target at some moment about twice as often as they say done
    there (trial S14), and the classical estimate they already compute is within 0.2 rad of
    the true rotation in 96 % of held-out frames (the probe, docs/tasks/visual-dexterity.md).
    The slower approach is the classical controller's too: the students pass through the
    tolerance in about 2 control steps (their teacher is given a new target the step it gets
    there, so it never learned to stop), and a slower hand near the goal gives the rule more
    frames in which to see it."""
    est = rotation_angle(rel)
    if approach_angle > 0:  # clipped first, as the env clips: a scaled 3 would still act as 1
        joints = out[..., :-1]
        slow = torch.where((est < approach_angle)[..., None],
                           joints.clamp(-1.0, 1.0) * approach_scale, joints)  # fmt: skip
        out = torch.cat((slow, out[..., -1:]), -1)
    if rule == "learned":
        return out
    close = est < angle
    if rule == "both":
        close = close & (out[..., -1] > 0)
    done = torch.where(close, 1.0, -1.0).to(out.dtype)
    return torch.cat((out[..., :-1], done[..., None]), -1)


class PointRNNModel(RNNModel):
    """rsl_rl's RNNModel whose input is [PointEncoder(points), normalised other groups]."""

    def __init__(self, obs, obs_groups, obs_set, output_dim, hidden_dims=(256, 128),
                 activation="relu", obs_normalization=True, distribution_cfg=None,
                 rnn_type="gru", rnn_hidden_dim=256, rnn_num_layers=1, point_dim=4,
                 num_sources=3, point_features=(64, 128, 256),
                 point_normalization=True, point_pooling="max", point_centre_sources=False,
                 point_goal_rotation=False, point_goal_icp=0,
                 pose_label_group="", done_rule="learned", done_angle=0.3,
                 approach_angle=0.0, approach_scale=1.0) -> None:  # fmt: skip
        self._point_cfg = (int(point_dim), int(num_sources), tuple(point_features),
                           bool(point_normalization), str(point_pooling),
                           bool(point_centre_sources), bool(point_goal_rotation),
                           int(point_goal_icp))  # fmt: skip
        self.pose_label_group = str(pose_label_group)
        if done_rule not in DONE_RULES:
            raise ValueError(f"done_rule must be one of {DONE_RULES}, got {done_rule!r}")
        if (done_rule != "learned" or approach_angle > 0) and not point_goal_rotation:
            raise ValueError(f"done_rule={done_rule!r} and approach_angle={approach_angle} "
                             f"read the point network's estimate of the rotation against the "
                             f"goal: they need point_goal_rotation")  # fmt: skip
        self.done_rule, self.done_angle = str(done_rule), float(done_angle)
        self.approach_angle, self.approach_scale = float(approach_angle), float(approach_scale)
        self._pose_io: tuple[torch.Tensor, torch.Tensor] | None = None
        self._proprio_normalization = obs_normalization
        # the parent normalises the whole latent: here only the proprioception is normalised
        super().__init__(obs, obs_groups, obs_set, output_dim, hidden_dims, activation, False,
                         distribution_cfg, rnn_type, rnn_hidden_dim, rnn_num_layers)  # fmt: skip
        self.obs_normalization = obs_normalization  # what rsl_rl's update checks

    def _get_obs_dim(self, obs, obs_groups, obs_set):
        groups, _ = super()._get_obs_dim(obs, obs_groups, obs_set)
        if len(groups) < 1:
            raise ValueError("PointRNNModel needs the point group first in its obs groups")
        point_dim, num_sources, features, normalize, pooling, centre, goal_rot, icp = (
            self._point_cfg
        )
        width = self._point_width = obs[groups[0]].shape[-1]
        if width % point_dim:
            raise ValueError(
                f"point group '{groups[0]}' has {width} values, not a multiple of point_dim "
                f"{point_dim}"
            )
        self.encoder = PointEncoder(point_dim, num_sources, features, normalize, pooling, centre,
                                    goal_rot, icp)  # fmt: skip
        if icp:
            blocks = source_blocks(self.encoder.split(obs[groups[0]])[1])
            if blocks is None:
                raise ValueError(
                    f"point_goal_icp needs the object's and the goal's points (sources 1 and 2) "
                    f"each in one block at the same place in every frame of '{groups[0]}' "
                    f"(stage 1's synthetic clouds); this observation's are not"
                )
            self.encoder.goal_blocks = blocks
        if self.pose_label_group:
            if self.pose_label_group not in obs.keys():
                raise ValueError(f"the pose head's label group '{self.pose_label_group}' is not "
                                 f"among the env's observation groups {list(obs.keys())}")  # fmt: skip
            d, k = self.encoder.out_dim, obs[self.pose_label_group].shape[-1]
            self.pose_head = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, k))
        rest = sum(obs[g].shape[-1] for g in groups[1:])
        self._input_width = width + rest  # the concatenated groups an exported model reads
        self.proprio_normalizer = (
            EmpiricalNormalization(rest) if self._proprio_normalization and rest else nn.Identity()
        )
        return groups, self.encoder.out_dim + rest

    def _features(self, obs) -> torch.Tensor:
        feat = self.encoder(obs[self.obs_groups[0]])
        if self.pose_label_group and torch.is_grad_enabled():
            # kept for pose_loss: the prediction of the forward pass being trained, its label
            self._pose_io = (self.pose_head(feat), obs[self.pose_label_group].to(feat.dtype))
        if len(self.obs_groups) == 1:
            return feat
        return self.join_proprio(feat, torch.cat([obs[g] for g in self.obs_groups[1:]], dim=-1))

    def join_proprio(self, feat: torch.Tensor, rest: torch.Tensor) -> torch.Tensor:
        """The RNN's input: the point feature, then the other groups ``rest`` normalised."""
        return torch.cat((feat, self.proprio_normalizer(rest)), -1)

    def pose_loss(self) -> torch.Tensor | None:
        """MSE of the pose head against its label on the last forward pass run with
        gradients (``None`` without a pose head, or before such a pass); consumed."""
        io, self._pose_io = self._pose_io, None
        return None if io is None else nn.functional.mse_loss(*io)

    def get_latent(self, obs, masks=None, hidden_state=None) -> torch.Tensor:
        return self.rnn(self._features(obs), masks, hidden_state).squeeze(0)

    def forward(self, obs, masks=None, hidden_state=None, stochastic_output=False):
        out = super().forward(obs, masks, hidden_state, stochastic_output)
        if self._acts_by_rule() and not torch.is_grad_enabled():
            # acting (rollouts, evaluation): the rule decides the done action (and slows the
            # approach); the training pass keeps the learned output, so that the done head
            # still learns its label and the joints the teacher's actions
            out = self._apply_rule(out)
        return out

    def _acts_by_rule(self) -> bool:
        return self.done_rule != "learned" or self.approach_angle > 0

    def _apply_rule(self, out: torch.Tensor) -> torch.Tensor:
        return apply_done_rule(out, self.encoder.last_goal_rotation, self.done_rule,
                               self.done_angle, self.approach_angle, self.approach_scale)  # fmt: skip

    def update_normalization(self, obs) -> None:
        self.encoder.update_normalization(obs[self.obs_groups[0]])
        if self._proprio_normalization and len(self.obs_groups) > 1:
            rest = torch.cat([obs[g] for g in self.obs_groups[1:]], dim=-1)
            self.proprio_normalizer.update(rest)

    def as_jit(self) -> nn.Module:
        """The student for TorchScript: ``forward(obs [1, D]) -> actions [1, A]``, the recurrent
        state kept inside, ``reset()`` clears it (rsl_rl's exported-model interface). ``obs``
        is the groups the student reads, concatenated in its order (points first).

        rsl_rl's own ``as_jit`` copies only the RNN and the MLP head, not this class's point
        network, and the point network's reshapes by point and batched eigendecomposition do
        not compile under ``torch.jit.script``: the stateless step (:class:`_PointStep`) is
        traced for one world, and the small stateful wrapper around it is scripted."""
        step = _PointStep(self)
        with torch.no_grad():
            traced = torch.jit.trace(step, step.get_dummy_inputs(), check_trace=False)
        wrapper = _JitPointLSTM if step.rnn_type == "lstm" else _JitPointGRU
        return wrapper(traced, step.rnn.num_layers, step.rnn.hidden_size)

    def as_onnx(self, verbose: bool = False) -> nn.Module:
        """The student for ONNX, stateless as rsl_rl's recurrent ONNX models: inputs ``obs``,
        ``h_in`` (and ``c_in`` for an LSTM), outputs ``actions``, ``h_out`` (``c_out``).

        ONNX has no eigendecomposition operator, so a student whose point network estimates
        the goal's rotation from principal axes (``point_goal_rotation``) has no ONNX form:
        ``NotImplementedError`` says so (its TorchScript export, :meth:`as_jit`, has)."""
        if self.encoder.goal_rotation:
            raise NotImplementedError(
                "this student's point network estimates the goal's rotation from principal axes "
                "(point_goal_rotation), an eigendecomposition that ONNX has no operator for: "
                "only its TorchScript form can be written"
            )
        return _PointStep(self)


class _PointStep(nn.Module):
    """One stateless step of a :class:`PointRNNModel`, for export: a copy of the model (its
    point network, normalisers, RNN and MLP head; its pose head does not act);
    ``forward(obs, h_in[, c_in])`` returns the deterministic actions and the next state.
    ``obs`` [N, D] is the point group's P·C values, then the other groups'; the state is
    [layers, N, hidden]."""

    def __init__(self, model: PointRNNModel) -> None:
        import copy

        super().__init__()
        self.model = copy.deepcopy(model).cpu().eval()
        self.rnn = self.model.rnn.rnn  # the torch module, without rsl_rl's state-keeping wrapper
        self.deterministic_output = (model.distribution.as_deterministic_output_module()
                                     if model.distribution is not None else nn.Identity())  # fmt: skip
        self.rnn_type = "lstm" if isinstance(self.rnn, nn.LSTM) else "gru"
        self.point_width = int(model._point_width)
        self.input_size = int(model._input_width)

    def forward(self, obs: torch.Tensor, h_in: torch.Tensor, c_in: torch.Tensor | None = None):
        feat = self.model.encoder(obs[:, : self.point_width])
        if self.input_size > self.point_width:
            feat = self.model.join_proprio(feat, obs[:, self.point_width :])
        if self.rnn_type == "lstm":
            y, (h, c) = self.rnn(feat.unsqueeze(0), (h_in, c_in))
            return self._act(y), h, c
        y, h = self.rnn(feat.unsqueeze(0), h_in)
        return self._act(y), h

    def _act(self, y: torch.Tensor) -> torch.Tensor:
        out = self.deterministic_output(self.model.mlp(y.squeeze(0)))
        if self.model._acts_by_rule():
            out = self.model._apply_rule(out)
        return out

    def get_dummy_inputs(self) -> tuple[torch.Tensor, ...]:
        """One world's inputs, zero observations and state (also rsl_rl's ONNX interface)."""
        h = torch.zeros(self.rnn.num_layers, 1, self.rnn.hidden_size)
        obs = torch.zeros(1, self.input_size)
        return (obs, h, h.clone()) if self.rnn_type == "lstm" else (obs, h)

    @property
    def input_names(self) -> list[str]:
        return ["obs", "h_in", "c_in"] if self.rnn_type == "lstm" else ["obs", "h_in"]

    @property
    def output_names(self) -> list[str]:
        return ["actions", "h_out", "c_out"] if self.rnn_type == "lstm" else ["actions", "h_out"]


class _JitPointGRU(nn.Module):
    """A traced :class:`_PointStep` (GRU) with its state kept inside, for one world."""

    def __init__(self, step, layers: int, hidden: int) -> None:
        super().__init__()
        self.step = step
        self.register_buffer("hidden_state", torch.zeros(layers, 1, hidden))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out, h = self.step(x, self.hidden_state)
        self.hidden_state[:] = h
        return out

    @torch.jit.export
    def reset(self) -> None:
        self.hidden_state[:] = 0.0


class _JitPointLSTM(nn.Module):
    """A traced :class:`_PointStep` (LSTM) with its state kept inside, for one world."""

    def __init__(self, step, layers: int, hidden: int) -> None:
        super().__init__()
        self.step = step
        self.register_buffer("hidden_state", torch.zeros(layers, 1, hidden))
        self.register_buffer("cell_state", torch.zeros(layers, 1, hidden))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out, h, c = self.step(x, self.hidden_state, self.cell_state)
        self.hidden_state[:] = h
        self.cell_state[:] = c
        return out

    @torch.jit.export
    def reset(self) -> None:
        self.hidden_state[:] = 0.0
        self.cell_state[:] = 0.0


# ------------------------------------------------------------------ the teacher's labels
class _ClippedLabel:
    """Mixin: the wrapped teacher's actions, clipped to [−clip, clip] (the range the env
    clips every action to) before they label the student. A PPO actor's mean is unbounded,
    and off its own state distribution, where DAgger's student takes it, it can be far
    outside the range (a Visual Dexterity teacher's reached 7 where the env applies 1): the
    env acts alike on all of them, and unclipped they dominate the behaviour-cloning loss.
    ``clip`` 0 keeps them as the teacher gives them. Its parameters are exactly the
    teacher's: the PPO checkpoint loads strictly."""

    def __init__(self, *args, action_clip: float = 1.0, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.action_clip = float(action_clip)

    def forward(self, obs, masks=None, hidden_state=None, stochastic_output=False):
        act = super().forward(obs, masks, hidden_state, stochastic_output)
        return act.clamp(-self.action_clip, self.action_clip) if self.action_clip > 0 else act


class MLPClippedTeacher(_ClippedLabel, MLPModel):
    """An MLP teacher (rsl-ppo with ``rnn_type=none``) whose actions are clipped."""


class RNNClippedTeacher(_ClippedLabel, RNNModel):
    """A recurrent teacher whose actions are clipped."""


class _ErrorLabel(_ClippedLabel):
    """Mixin: the wrapped teacher acts as trained (its actions clipped, :class:`_ClippedLabel`)
    and appends the env's ``aux`` observation (tol − orientation error, rad, privileged) as
    one more output, the label of the student's auxiliary head, clipped to [−label_clip,
    label_clip] where ``label_clip`` > 0 (rsl-distill ``done_label_clip``). Its parameters are
    exactly the teacher's (the PPO checkpoint loads strictly); only ``output_dim`` is one less
    than the env's action count."""

    label_group = "aux"

    def __init__(self, obs, obs_groups, obs_set, output_dim, *args, label_clip: float = 0.0,
                 **kwargs) -> None:  # fmt: skip
        if self.label_group not in obs.keys():
            raise ValueError(
                f"the done label needs the env's '{self.label_group}' observation group "
                "(visual-reorient: --set done_action=true)"
            )
        super().__init__(obs, obs_groups, obs_set, output_dim - 1, *args, **kwargs)
        self.label_clip = float(label_clip)

    def forward(self, obs, masks=None, hidden_state=None, stochastic_output=False):
        act = super().forward(obs, masks, hidden_state, stochastic_output)
        label = obs[self.label_group].to(act.dtype)
        if self.label_clip > 0:
            label = label.clamp(-self.label_clip, self.label_clip)
        return torch.cat((act, label), -1)


class MLPTeacherWithErrorLabel(_ErrorLabel, MLPModel):
    """An MLP teacher (rsl-ppo with ``rnn_type=none``) with the error label appended."""


class RNNTeacherWithErrorLabel(_ErrorLabel, RNNModel):
    """A recurrent teacher with the error label appended."""
