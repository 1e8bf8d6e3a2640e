"""Joint-space reconstruction loss, differentiable materialisation, semantic head and loss."""

from __future__ import annotations

import pytest
import torch

from semoco_motion.canonical import canonicalize
from semoco_motion.skeleton import SMPL22_IN_SOMA77
from semoco_motion.stats import RunningStats
from semoco_motion.umr import SOMA77_LAYOUT, encode_umr, materialize_motion
from semoco_tokenizer.models import CodecConfig, SemanticHead, SeMoCo, semantic_loss
from semoco_tokenizer.models.config import LossWeights
from semoco_tokenizer.train.losses import LOSS_TERMS, CodecLoss, records_to_joints


@pytest.fixture
def clip(motion):
    canon, _ = canonicalize(motion)
    return canon, encode_umr(canon)


def make_loss(records: torch.Tensor, skeleton) -> CodecLoss:
    stats = RunningStats(499)
    stats.update(records)
    return CodecLoss(stats.finalize(binary_channels=SOMA77_LAYOUT.contacts), skeleton)


# --- materialisation -----------------------------------------------------------------


def test_records_to_joints_matches_materialize_motion(clip):
    canon, umr = clip
    ref = materialize_motion(umr.records, umr.anchor, canon.skeleton).joints()  # [N, J, 3]
    ours = records_to_joints(umr.records[None], canon.skeleton, anchor=umr.anchor[None])[0]
    assert ours.shape == ref.shape
    assert (ours - ref).abs().max() < 1e-5
    # without an anchor: frames 1..N-1 with the planar root integrated from the origin
    start = torch.tensor([umr.anchor[0], 0.0, umr.anchor[2]])
    free = records_to_joints(umr.records[None], canon.skeleton)[0]
    assert (free - (ref[1:] - start)).abs().max() < 1e-5
    # a window from mid-clip: the same joints, shifted by the window's start root position
    window = records_to_joints(umr.records[None, 40:72], canon.skeleton)[0]
    offset = ref[40, 0] * torch.tensor([1.0, 0.0, 1.0])
    assert (window - (ref[41:73] - offset)).abs().max() < 1e-5


def test_records_to_joints_is_differentiable(clip):
    canon, umr = clip
    records = umr.records[None, :16].clone().requires_grad_(True)
    records_to_joints(records, canon.skeleton).sum().backward()
    g = records.grad[0]
    assert torch.isfinite(g).all()
    L = SOMA77_LAYOUT
    for sl in (L.root_delta_local, L.root_delta_world, L.root_height, L.root_rotation, L.joint_rotations):
        assert g[:, sl].abs().sum() > 0
    # supervision-only channels do not enter the materialisation
    for sl in (L.root_velocity_short, L.root_velocity_long, L.key_displacements, L.contacts):
        assert g[:, sl].abs().sum() == 0


# --- loss terms ---------------------------------------------------------------------------


def test_loss_of_the_target_itself(clip):
    canon, umr = clip
    loss_fn = make_loss(umr.records, canon.skeleton)
    target = (umr.records[None, :64] - loss_fn.mean) / loss_fn.std
    terms = loss_fn(target, target)
    assert set(terms) == {*LOSS_TERMS[:4], "total"}
    for name in ("joints_m", "velocity_m_per_frame", "acceleration_m_per_frame2"):
        assert terms[name] < 1e-5
    # feet in contact move < 0.15 m/s (the contact rule), i.e. < 3 mm per 50 Hz frame
    assert 0 <= terms["foot_skate_m_per_frame"] < 0.15 / 50


def test_foot_skate_only_counts_contact_frames(clip):
    canon, umr = clip
    loss_fn = make_loss(umr.records, canon.skeleton)
    target = (umr.records[None, :32] - loss_fn.mean) / loss_fn.std
    moved = target.clone()
    moved[..., SOMA77_LAYOUT.root_delta_world] += 0.05 / loss_fn.std[SOMA77_LAYOUT.root_delta_world]
    moved[..., SOMA77_LAYOUT.root_delta_local] += 0.05 / loss_fn.std[SOMA77_LAYOUT.root_delta_local]
    with_contacts = target.clone()
    with_contacts[..., SOMA77_LAYOUT.contacts] = 1.0
    no_contacts = target.clone()
    no_contacts[..., SOMA77_LAYOUT.contacts] = 0.0
    assert loss_fn(moved, with_contacts)["foot_skate_m_per_frame"] > 0.02  # the whole body slides
    assert loss_fn(moved, no_contacts)["foot_skate_m_per_frame"] == 0


def test_weighted_total_and_mask(clip):
    canon, umr = clip
    loss_fn = make_loss(umr.records, canon.skeleton)
    target = (umr.records[None, :32] - loss_fn.mean) / loss_fn.std
    pred = target + 0.1 * torch.randn_like(target)
    terms = loss_fn(pred, target, commitment=torch.tensor(2.0), semantic=torch.tensor(0.5))
    w = CodecConfig().loss
    expect = (w.joints * terms["joints_m"] + w.velocity * terms["velocity_m_per_frame"]
              + w.acceleration * terms["acceleration_m_per_frame2"]
              + w.foot_skate * terms["foot_skate_m_per_frame"] + w.commitment * 2.0 + w.semantic * 0.5)  # fmt: skip
    assert torch.allclose(terms["total"], expect)
    # masked frames do not count: garbage there leaves the loss unchanged
    mask = torch.ones(1, 32, dtype=torch.bool)
    mask[:, 24:] = False
    spoiled = pred.clone()
    spoiled[:, 24:] += 5.0
    a, b = loss_fn(pred, target, mask), loss_fn(spoiled, target, mask)
    for name in LOSS_TERMS[:4]:
        assert torch.allclose(a[name], b[name]), name


def test_codec_loss_falls_on_a_fixed_batch(clip):
    canon, umr = clip
    loss_fn = make_loss(umr.records, canon.skeleton)
    target = torch.stack([umr.records[:32], umr.records[40:72]])
    target = (target - loss_fn.mean) / loss_fn.std
    torch.manual_seed(0)
    model = SeMoCo(CodecConfig.tiny()).train()
    teacher = torch.nn.functional.normalize(torch.randn(2, 32), dim=-1)
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3, weight_decay=1e-4, betas=(0.9, 0.95))
    history = []
    for _ in range(30):
        out = model(target)
        terms = loss_fn(out.reconstruction, target, commitment=out.commitment,
                        semantic=semantic_loss(out.semantic_descriptor, teacher))  # fmt: skip
        assert all(torch.isfinite(v) for v in terms.values())
        opt.zero_grad()
        terms["total"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        history.append({k: float(v.detach()) for k, v in terms.items()})
    first, last = history[0], history[-1]
    assert last["total"] < 0.6 * first["total"]
    assert last["joints_m"] < 0.6 * first["joints_m"]
    assert last["semantic"] < first["semantic"]


# --- semantic head -------------------------------------------------------------------------


def test_semantic_head_is_unit_and_mask_aware():
    torch.manual_seed(0)
    head = SemanticHead(8, 8, 4)
    z = torch.randn(2, 16, 8)
    out = head(z)
    assert out.shape == (2, 4) and torch.allclose(out.norm(dim=-1), torch.ones(2))
    mask = torch.ones(2, 16, dtype=torch.bool)
    mask[0, 10:] = False
    spoiled = z.clone()
    spoiled[0, 10:] = 100.0
    assert torch.allclose(head(z, mask), head(spoiled, mask))
    assert torch.allclose(head(z, mask)[0], head(z[:1, :10])[0], atol=1e-6)


def test_semantic_loss_is_one_minus_cosine_with_a_frozen_teacher():
    a = torch.tensor([[1.0, 0.0], [0.0, 1.0]], requires_grad=True)
    teacher = torch.tensor([[1.0, 0.0], [1.0, 0.0]], requires_grad=True)
    loss = semantic_loss(a, teacher)
    assert torch.allclose(loss, torch.tensor(0.5))  # (0 + 1) / 2
    loss.backward()
    assert teacher.grad is None and a.grad is not None
    assert torch.allclose(semantic_loss(a, teacher, weight=torch.tensor([1.0, 0.0])), torch.tensor(0.0))


def test_root_rotation_term_sees_a_turn(clip):
    """The optional root-rotation L1 (issue 9): zero on the target, grows with a turn of the heading."""
    import dataclasses

    from semoco_motion.augment.heading import rotate_records

    canon, umr = clip
    plain = make_loss(umr.records, canon.skeleton)
    stats = RunningStats(499)
    stats.update(umr.records)
    weights = dataclasses.replace(LossWeights(), root_rotation=1.0)
    loss_fn = CodecLoss(stats.finalize(binary_channels=SOMA77_LAYOUT.contacts), canon.skeleton, weights)
    target = (umr.records[None, :64] - loss_fn.mean) / loss_fn.std
    assert "root_rotation" not in plain(target, target)
    assert loss_fn(target, target)["root_rotation"] < 1e-6
    turned = [
        loss_fn((torch.from_numpy(rotate_records(umr.records[None, :64].numpy(), a)) - loss_fn.mean) / loss_fn.std,
                target)["root_rotation"].item()
        for a in (0.2, 1.0, 3.0)
    ]  # fmt: skip
    assert 0 < turned[0] < turned[1] < turned[2]
    t = loss_fn(target + 0.1, target)
    assert torch.isclose(t["total"], plain(target + 0.1, target)["total"] + t["root_rotation"])


def test_local_joints_root_path_and_records_terms(clip):
    """The optional pose, path and record L1s (issue 9): zero on the target; the pose term ignores a
    change of the whole path, which the path term and the paper's joint term see; a bent joint moves
    the pose and not the path; the record term is the mean |difference|."""
    import dataclasses

    canon, umr = clip
    plain = make_loss(umr.records, canon.skeleton)
    stats = RunningStats(499)
    stats.update(umr.records)
    weights = dataclasses.replace(
        LossWeights(),
        local_joints=2.0,
        local_velocity=1.5,
        local_acceleration=0.7,
        root_path=3.0,
        records=0.5,
    )
    loss_fn = CodecLoss(stats.finalize(binary_channels=SOMA77_LAYOUT.contacts), canon.skeleton, weights)
    target = (umr.records[None, :64] - loss_fn.mean) / loss_fn.std
    assert not {"local_joints_m", "root_path_m", "records"} & set(plain(target, target))
    same = loss_fn(target, target)
    assert same["local_joints_m"] < 1e-6 and same["root_path_m"] < 1e-6 and same["records"] == 0
    pose_weights = dataclasses.replace(LossWeights(), local_joints=2.0)
    pose_only = CodecLoss(
        stats.finalize(binary_channels=SOMA77_LAYOUT.contacts), canon.skeleton, pose_weights
    )
    # the pose's velocity terms are computed only when weighted
    assert "local_joints_m" in pose_only(target, target)
    assert "local_velocity_m_per_frame" not in pose_only(target, target)
    # a faster walk (every planar displacement larger) moves the path, not the pose
    fast = target.clone()
    for sl in (SOMA77_LAYOUT.root_delta_local, SOMA77_LAYOUT.root_delta_world):
        fast[..., sl] += 0.01 / loss_fn.std[sl]
    t = loss_fn(fast, target)
    assert t["joints_m"] > 1e-2 and t["local_joints_m"] < 1e-5 and t["local_velocity_m_per_frame"] < 1e-5
    assert torch.isclose(t["root_path_m"], t["joints_m"], rtol=1e-4)  # the whole body moved with it
    # a bent joint moves the pose
    bent = target.clone()
    bent[..., SOMA77_LAYOUT.joint_rotations.start : SOMA77_LAYOUT.joint_rotations.start + 6] += 1.0
    t = loss_fn(bent, target)
    assert t["local_joints_m"] > 1e-4 and t["root_path_m"] < 1e-6
    assert torch.isclose(t["records"], (bent - target).abs().mean())
    # a bend that grows over the window: the pose's velocity and acceleration see it too
    ramp = torch.linspace(0.0, 1.0, bent.shape[1])[None, :, None]
    bent = target + (bent - target) * ramp
    t = loss_fn(bent, target)
    assert t["local_velocity_m_per_frame"] > 1e-6 and t["local_acceleration_m_per_frame2"] >= 0
    extra = (2.0 * t["local_joints_m"] + 1.5 * t["local_velocity_m_per_frame"]
             + 0.7 * t["local_acceleration_m_per_frame2"] + 3.0 * t["root_path_m"] + 0.5 * t["records"])  # fmt: skip
    assert torch.isclose(t["total"], plain(bent, target)["total"] + extra)


def _bent(target: torch.Tensor, skeleton, joint: str) -> torch.Tensor:
    """``target`` with ``joint``'s 6D channels moved by 1 (normalised units)."""
    rotations = SOMA77_LAYOUT.joint_rotations.start + 6 * (skeleton.index(joint) - 1)  # 6D per non-root joint
    bent = target.clone()
    bent[..., rotations : rotations + 6] += 1.0
    return bent


def _body_pose_error(loss_fn: CodecLoss, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Pelvis-aligned differences of the 22 body joints, ``[B, T, 22, 3]``."""
    p, t = loss_fn.joints(pred), loss_fn.joints(target)
    return ((p - p[..., :1, :]) - (t - t[..., :1, :]))[..., list(SMPL22_IN_SOMA77), :]


def test_body_joints_term_is_the_pose_l1_on_the_22_body_joints(clip):
    """loss.body_joints (issue 9): the pelvis-aligned L1 of the SMPL-22 joints only, so a bent finger,
    which moves only finger joints, leaves it at zero while the 77-joint pose term sees it."""
    import dataclasses

    canon, umr = clip
    stats = RunningStats(499)
    stats.update(umr.records)
    norm = stats.finalize(binary_channels=SOMA77_LAYOUT.contacts)
    weights = dataclasses.replace(LossWeights(), local_joints=2.0, body_joints=3.0)
    loss_fn = CodecLoss(norm, canon.skeleton, weights)
    assert loss_fn.body_joints == list(SMPL22_IN_SOMA77)
    target = (umr.records[None, :64] - loss_fn.mean) / loss_fn.std
    assert loss_fn(target, target)["body_joints_m"] < 1e-6
    assert "body_joints_m" not in CodecLoss(norm, canon.skeleton)(target, target)
    t = loss_fn(_bent(target, canon.skeleton, "LeftHandIndex1"), target)
    assert t["body_joints_m"] < 1e-6 < t["local_joints_m"]
    # a bent knee moves body joints: the term is the L1 over those 22 alone
    bent = _bent(target, canon.skeleton, "LeftShin")
    t = loss_fn(bent, target)
    manual = _body_pose_error(loss_fn, bent, target).abs().mean()
    assert t["body_joints_m"] > 1e-4 and torch.isclose(t["body_joints_m"], manual, rtol=1e-5)
    plain = CodecLoss(norm, canon.skeleton, dataclasses.replace(weights, body_joints=0.0))(bent, target)
    assert torch.isclose(t["total"], plain["total"] + 3.0 * t["body_joints_m"])


def test_body_joints_l2_is_the_squared_pose_error_on_the_22_body_joints(clip):
    """loss.body_joints_l2 (issue 9): the mean squared pelvis-aligned distance of the SMPL-22 joints."""
    import dataclasses

    canon, umr = clip
    stats = RunningStats(499)
    stats.update(umr.records)
    norm = stats.finalize(binary_channels=SOMA77_LAYOUT.contacts)
    weights = dataclasses.replace(LossWeights(), body_joints_l2=20.0)
    loss_fn = CodecLoss(norm, canon.skeleton, weights)
    target = (umr.records[None, :64] - loss_fn.mean) / loss_fn.std
    assert loss_fn(target, target)["body_joints_l2"] < 1e-10
    assert "body_joints_l2" not in CodecLoss(norm, canon.skeleton)(target, target)
    bent = _bent(target, canon.skeleton, "LeftShin")
    t = loss_fn(bent, target)
    manual = _body_pose_error(loss_fn, bent, target).pow(2).sum(-1).mean()
    assert t["body_joints_l2"] > 1e-6 and torch.isclose(t["body_joints_l2"], manual, rtol=1e-5)
    plain = CodecLoss(norm, canon.skeleton, LossWeights())(bent, target)
    assert torch.isclose(t["total"], plain["total"] + 20.0 * t["body_joints_l2"])
