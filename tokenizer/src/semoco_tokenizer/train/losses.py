"""SeMoCo's training objective (paper eqs. reconstruction-objective and sup-semoco-weights).

The reconstruction loss lives in joint space: both the decoded and the
target records are de-normalised and materialised into joint positions
(eq. umr-materialization: planar root integrated from the mean of the local
and world displacements, absolute height and rotations, forward kinematics),
then compared by

    L1(P, P^) + 0.5 L1(dP, dP^) + 0.25 L1(d2P, d2P^) + 0.5 skate(P^) + 0.02 L_VQ (+ 0.15 L_sem)

and, each only when its ``LossWeights`` entry is set (none is the paper's; all 0 by
default; ``configs/tiny.yaml`` says which the tiny config turns on and why):

* ``root_rotation``: L1 on the de-normalised root-rotation 6D channels;
* ``local_joints_m``: the joint L1 on pelvis-aligned positions (the pose alone,
  as MPJPE measures it: in the paper's term the window's integrated root path
  shares the gradient with the pose), and ``local_velocity_m_per_frame`` /
  ``local_acceleration_m_per_frame2`` on its first and second differences;
* ``root_path_m``: the joint L1 on the root joint alone (its integrated path);
* ``records``: L1 on the normalised records, every channel;
* ``body_joints_l2``: the squared pelvis-aligned error of the 22 body joints (m^2),
  mean-seeking where every other term is an L1;

with d the first difference over frames (per frame, not per second, as the
paper defines the terms as temporal differences) and skate the horizontal
foot displacement per frame of the reconstruction at the target's contact
frames. Positions are in metres.

Anchor choice: a training window starts mid-clip, so its true anchor is not
in the batch. It is not needed: frame 0 comes from the anchor alone (the
same in P and P^, zero loss), and the anchor's root position shifts P and
P^ by the same constant, which cancels in every term. The loss therefore
materialises frames 1..T of a window with the planar root integrated from
the origin. :func:`records_to_joints` takes an optional anchor to reproduce
``semoco_motion.umr.materialize_motion`` exactly (frames 0..T).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from semoco_motion.kinematics import forward_kinematics
from semoco_motion.skeleton import Skeleton, get_skeleton, joint_role
from semoco_motion.stats import NormStats
from semoco_motion.umr import UMRLayout, materialize_root_and_rotations
from semoco_tokenizer.models.config import CodecConfig, LossWeights

#: Keys of the loss dictionary, in the order of eq. reconstruction-objective.
LOSS_TERMS: tuple[str, ...] = ("joints_m", "velocity_m_per_frame", "acceleration_m_per_frame2",
                               "foot_skate_m_per_frame", "commitment", "semantic")  # fmt: skip


def records_to_joints(
    records: Tensor,
    skeleton: Skeleton,
    layout: UMRLayout | None = None,
    anchor: Tensor | None = None,
) -> Tensor:
    """Differentiable, batched UMR materialisation + FK (eq. umr-materialization).

    Args:
        records: ``[B, T, D]`` de-normalised records (record t = the
            transition into frame t + 1).
        skeleton: the skeleton the records were made on.
        layout: the record layout (default: from the skeleton).
        anchor: optional ``[B, 3 + 6J]`` clip anchors (frame 0).

    Returns:
        Joint positions in metres: ``[B, T, J, 3]`` for frames 1..T with the
        planar root integrated from the origin, or, with an anchor,
        ``[B, T + 1, J, 3]`` for frames 0..T exactly as
        ``semoco_motion.umr.materialize_motion`` gives them.
    """
    layout = layout or UMRLayout.for_skeleton(skeleton)
    if records.ndim != 3 or records.shape[-1] != layout.dim:
        raise ValueError(f"records of shape {tuple(records.shape)}; expected [B, T, {layout.dim}]")
    root, local = materialize_root_and_rotations(records, layout, anchor)
    return forward_kinematics(skeleton, root, local)[1]


def _frame_mean(per_frame: Tensor, weight: Tensor) -> Tensor:
    """Weighted mean of ``[B, F]`` values with frame weights ``[B, F]``."""
    return (per_frame * weight).sum() / weight.sum().clamp_min(1.0)


def _masked_l1(a: Tensor, b: Tensor, weight: Tensor) -> Tensor:
    """Mean |a - b| over ``[B, F, J, 3]`` with frame weights ``[B, F]``."""
    return _frame_mean((a - b).abs().mean(dim=(-2, -1)), weight)


def _difference_l1s(pred: Tensor, tgt: Tensor, frame: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """L1s of the first and second frame differences of positions ``[B, F, J, 3]``.

    Returns ``(velocity L1, acceleration L1, pred's first differences [B, F-1, J, 3], their
    frame weights [B, F-1])``: a difference counts where both of its frames are real.
    """
    v_pred, v_tgt = pred[:, 1:] - pred[:, :-1], tgt[:, 1:] - tgt[:, :-1]
    v_frame = frame[:, 1:] * frame[:, :-1]
    velocity = _masked_l1(v_pred, v_tgt, v_frame)
    a_pred, a_tgt = v_pred[:, 1:] - v_pred[:, :-1], v_tgt[:, 1:] - v_tgt[:, :-1]
    acceleration = _masked_l1(a_pred, a_tgt, v_frame[:, 1:] * v_frame[:, :-1])
    return velocity, acceleration, v_pred, v_frame


class CodecLoss(nn.Module):
    """The codec objective on normalised records; returns every term and the weighted total.

    Holds the normalisation statistics as buffers (so it follows the model
    to its device) and runs in float32 outside autocast: forward kinematics
    over a 77-joint chain in bf16 would lose millimetres.
    """

    mean: Tensor
    std: Tensor

    def __init__(
        self,
        stats: NormStats,
        skeleton: Skeleton,
        weights: LossWeights | None = None,
        layout: UMRLayout | None = None,
        contact_joints: tuple[int, ...] | None = None,
    ) -> None:
        super().__init__()
        self.skeleton = skeleton
        self.layout = layout or UMRLayout.for_skeleton(skeleton)
        self.weights = weights or LossWeights()
        self.contact_joints = list(contact_joints or joint_role(skeleton, "contact"))
        # only when weighted: a skeleton without a built-in body subset trains without these terms
        body_terms = self.weights.body_joints or self.weights.body_joints_l2
        self.body_joints = list(joint_role(skeleton, "body")) if body_terms else []
        if len(self.contact_joints) != self.layout.num_contacts:
            raise ValueError(
                f"{len(self.contact_joints)} contact joints for {self.layout.num_contacts} contact channels"
            )
        if stats.mean.shape != (self.layout.dim,):
            raise ValueError(f"statistics of dim {stats.mean.shape}; the layout has {self.layout.dim}")
        self.register_buffer("mean", torch.as_tensor(stats.mean, dtype=torch.float32), persistent=False)
        self.register_buffer("std", torch.as_tensor(stats.std, dtype=torch.float32), persistent=False)

    @classmethod
    def from_config(cls, config: CodecConfig, stats: NormStats) -> CodecLoss:
        """The loss for ``config``'s skeleton and weights."""
        return cls(stats, get_skeleton(config.skeleton), config.loss)

    def denormalize(self, records: Tensor) -> Tensor:
        """Normalised ``[B, T, D]`` -> physical units (float32)."""
        return records.float() * self.std + self.mean

    def joints(self, records: Tensor) -> Tensor:
        """Normalised records ``[B, T, D]`` -> joints ``[B, T, J, 3]`` (frames 1..T, metres)."""
        return records_to_joints(self.denormalize(records), self.skeleton, self.layout)

    def forward(
        self,
        reconstruction: Tensor,
        target: Tensor,
        mask: Tensor | None = None,
        commitment: Tensor | None = None,
        semantic: Tensor | None = None,
        target_joints: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """All loss terms.

        Args:
            reconstruction: ``[B, T, D]`` decoded normalised records.
            target: ``[B, T, D]`` input normalised records.
            mask: ``[B, T]`` bool, true at real frames.
            commitment: scalar L_VQ from the codec (``CodecOutput.commitment``).
            semantic: scalar L_sem (``semantic_loss``), when the caller has a teacher.
            target_joints: ``[B, T, J, 3]`` the target's joints of frames 1..T with the planar
                root of frame 0 at the origin, when the caller has them (a window batch's
                ``joints[:, 1:]``, the reader's own frames): they replace the target's
                materialisation and FK, a sixth of a tiny training step (the two agree to 2 um).

        Returns:
            ``{name: scalar}`` for the names in :data:`LOSS_TERMS` (commitment
            and semantic only when given) and ``"total"``, the weighted sum.
        """
        if reconstruction.shape != target.shape:
            raise ValueError(f"reconstruction {tuple(reconstruction.shape)} and target {tuple(target.shape)}")
        b, t, _ = target.shape
        w = self.weights
        with torch.autocast(device_type=target.device.type, enabled=False):
            frame = torch.ones(b, t, device=target.device) if mask is None else mask.to(target.device).float()
            pred = self.joints(reconstruction)
            with torch.no_grad():
                if target_joints is None:
                    tgt = self.joints(target)
                elif target_joints.shape != (b, t, *pred.shape[2:]):
                    raise ValueError(
                        f"target joints {tuple(target_joints.shape)}; expected {tuple(pred.shape)}"
                    )
                else:
                    tgt = target_joints.to(device=pred.device, dtype=pred.dtype)
                contacts = self.denormalize(target)[..., self.layout.contacts] > 0.5  # [B, T, C]
            terms: dict[str, Tensor] = {"joints_m": _masked_l1(pred, tgt, frame)}
            velocity, acceleration, v_pred, v_frame = _difference_l1s(pred, tgt, frame)
            terms["velocity_m_per_frame"], terms["acceleration_m_per_frame2"] = velocity, acceleration
            # record t's contact describes the transition into frame t + 1, i.e. v_pred[:, t - 1]
            feet = v_pred[:, :, self.contact_joints][..., [0, 2]]  # [B, T-1, C, 2]
            speed = torch.sqrt(feet.pow(2).sum(-1) + 1e-12)
            on = contacts[:, 1:].float() * v_frame[..., None]
            terms["foot_skate_m_per_frame"] = (speed * on).sum() / on.sum().clamp_min(1.0)
            total = (
                w.joints * terms["joints_m"]
                + w.velocity * terms["velocity_m_per_frame"]
                + w.acceleration * terms["acceleration_m_per_frame2"]
                + w.foot_skate * terms["foot_skate_m_per_frame"]
            )
            if w.root_rotation:
                rr = self.layout.root_rotation
                diff = (self.denormalize(reconstruction)[..., rr] - self.denormalize(target)[..., rr]).abs()
                terms["root_rotation"] = _frame_mean(diff.mean(-1), frame)
                total = total + w.root_rotation * terms["root_rotation"]
            pose_terms = bool(w.local_joints or w.local_velocity or w.local_acceleration)
            if pose_terms or w.body_joints or w.body_joints_l2:
                p_loc, t_loc = pred - pred[..., :1, :], tgt - tgt[..., :1, :]
            if pose_terms:
                terms["local_joints_m"] = _masked_l1(p_loc, t_loc, frame)
                total = total + w.local_joints * terms["local_joints_m"]
            if w.body_joints or w.body_joints_l2:
                body = self.body_joints
                p_body, t_body = p_loc[..., body, :], t_loc[..., body, :]  # [B, T, 22, 3]
            if w.body_joints:
                terms["body_joints_m"] = _masked_l1(p_body, t_body, frame)
                total = total + w.body_joints * terms["body_joints_m"]
            if w.body_joints_l2:
                squared = (p_body - t_body).pow(2).sum(-1).mean(-1)  # [B, T]
                terms["body_joints_l2"] = _frame_mean(squared, frame)
                total = total + w.body_joints_l2 * terms["body_joints_l2"]
            if w.local_velocity or w.local_acceleration:
                local_v, local_a, _, _ = _difference_l1s(p_loc, t_loc, frame)
                terms["local_velocity_m_per_frame"] = local_v
                terms["local_acceleration_m_per_frame2"] = local_a
                total = (total + w.local_velocity * terms["local_velocity_m_per_frame"]
                         + w.local_acceleration * terms["local_acceleration_m_per_frame2"])  # fmt: skip
            if w.root_path:
                terms["root_path_m"] = _masked_l1(pred[..., :1, :], tgt[..., :1, :], frame)
                total = total + w.root_path * terms["root_path_m"]
            if w.records:
                terms["records"] = _frame_mean(
                    (reconstruction.float() - target.float()).abs().mean(-1), frame
                )
                total = total + w.records * terms["records"]
            if commitment is not None:
                terms["commitment"] = commitment.float()
                total = total + w.commitment * terms["commitment"]
            if semantic is not None:
                terms["semantic"] = semantic.float()
                total = total + w.semantic * terms["semantic"]
        terms["total"] = total
        return terms
