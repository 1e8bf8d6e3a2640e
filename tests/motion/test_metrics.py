"""Every metric of semoco_motion.metrics against a hand-computed case."""

import math

import numpy as np
import pytest
import torch

from semoco_motion.errors import MotionInputError
from semoco_motion.metrics import (
    MeanStd,
    ade_m,
    align,
    best_of_k_ade_m,
    best_of_k_fde_m,
    chance_median_rank,
    chance_recall_at_k,
    diversity,
    fde_m,
    fid,
    foot_skate_m_s,
    foot_skate_stats,
    frechet_distance,
    gallery_ranks,
    gallery_retrieval,
    jerk_m_s3,
    mean_std,
    median_mpjpe_mm,
    median_rank,
    mm_dist,
    mpjpe_mm,
    pa_mpjpe_mm,
    per_sequence_mpjpe_mm,
    per_sequence_pa_mpjpe_mm,
    recall_at_k,
    reconstruction_report,
    repeat_metric,
    repeat_metrics,
    retrieval_ranks,
    similarity_procrustes,
)
from semoco_motion.skeleton import CONTACT_JOINTS4, SMPL22_IN_SOMA77

# 90 degrees about +y: x -> -z, z -> x
ROT_Y90 = torch.tensor([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]], dtype=torch.float64)


def _random_clip(frames: int, joints: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(frames, joints, 3, generator=g, dtype=torch.float64)


# --- reconstruction -------------------------------------------------------------------


def test_mpjpe_two_joints_hand_computed():
    # root at (0,1,0), joint 1 half a metre above it; the prediction is 5 m away in x
    # (removed by pelvis alignment) and its joint 1 is off by (3, 4, 0) cm = 50 mm.
    target = torch.tensor([[[0.0, 1.0, 0.0], [0.0, 1.5, 0.0]]], dtype=torch.float64)
    pred = torch.tensor([[[5.0, 1.0, 0.0], [5.03, 1.54, 0.0]]], dtype=torch.float64)
    assert mpjpe_mm(pred, target) == pytest.approx(25.0)  # (0 + 50) / 2
    assert mpjpe_mm(pred, target, joints=[1]) == pytest.approx(50.0)
    assert mpjpe_mm(pred.numpy(), target.numpy(), joints=[1]) == pytest.approx(50.0)
    # without alignment the 5 m root offset counts
    raw = mpjpe_mm(pred, target, root_index=None, joints=[0])
    assert raw == pytest.approx(5000.0)


def test_mpjpe_frame_weighted_and_median():
    # clip A: 1 frame, every joint 10 mm off; clip B: 3 frames, 30 mm off (root stays exact)
    base_a = torch.zeros(1, 3, 3, dtype=torch.float64)
    base_b = torch.zeros(3, 3, 3, dtype=torch.float64)
    off_a, off_b = base_a.clone(), base_b.clone()
    off_a[:, 1:, 0] = 0.015  # joints 1, 2 off by 15 mm -> mean over 3 joints 10 mm
    off_b[:, 1:, 2] = 0.045  # 45 mm -> 30 mm
    per = per_sequence_mpjpe_mm([off_a, off_b], [base_a, base_b])
    assert torch.allclose(per, torch.tensor([10.0, 30.0], dtype=torch.float64))
    # frame-weighted: (1 * 10 + 3 * 30) / 4
    assert mpjpe_mm([off_a, off_b], [base_a, base_b]) == pytest.approx(25.0)
    # median of two per-sequence values is their mean
    assert median_mpjpe_mm([off_a, off_b], [base_a, base_b]) == pytest.approx(20.0)
    # a batch tensor is B sequences
    batch_pred = torch.stack([off_b, off_b * 2])
    batch_target = torch.stack([base_b, base_b])
    assert torch.allclose(
        per_sequence_mpjpe_mm(batch_pred, batch_target), torch.tensor([30.0, 60.0], dtype=torch.float64)
    )


def test_pa_mpjpe_removes_similarity_but_not_mpjpe():
    target = _random_clip(12, 6, seed=1)
    drift = torch.linspace(0, 2, 12, dtype=torch.float64)[:, None, None] * torch.tensor([1.0, 0.0, 0.5])
    pred = 1.3 * target @ ROT_Y90.T + torch.tensor([0.4, -0.2, 3.0]) + drift
    assert mpjpe_mm(pred, target) > 100.0
    assert pa_mpjpe_mm(pred, target) == pytest.approx(0.0, abs=1e-9)
    assert pa_mpjpe_mm(pred, target, joints=[0, 2, 3]) == pytest.approx(0.0, abs=1e-9)


def test_pa_mpjpe_collapsed_prediction_hand_computed():
    # target: root at 0, joints at +-10 cm in x; the prediction puts every joint on the root,
    # so the best scale is 0 and the aligned prediction sits at the target centroid (0):
    # errors 0, 100, 100 mm -> 66.67 mm.
    target = torch.tensor([[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [-0.1, 0.0, 0.0]]], dtype=torch.float64)
    pred = torch.zeros_like(target) + torch.tensor([2.0, 1.0, 0.0])
    assert pa_mpjpe_mm(pred, target) == pytest.approx(200.0 / 3.0)


def test_pa_alignment_is_per_sequence_not_per_frame():
    # frame 0 is rotated one way, frame 1 the other: no single rotation fits both, so
    # per-sequence PA leaves an error that a per-frame fit would have removed.
    target = _random_clip(2, 5, seed=2)
    pred = target.clone()
    pred[0] = target[0] @ ROT_Y90.T
    pred[1] = target[1] @ ROT_Y90
    per_frame = per_sequence_pa_mpjpe_mm([pred[:1], pred[1:]], [target[:1], target[1:]])
    assert torch.allclose(per_frame, torch.zeros(2, dtype=torch.float64), atol=1e-9)
    assert pa_mpjpe_mm(pred, target) > 10.0


def test_procrustes_keeps_rotation_proper_for_a_mirror():
    target = _random_clip(1, 8, seed=3)[0]
    mirrored = target * torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
    fit = similarity_procrustes(mirrored, target)
    assert torch.linalg.det(fit.rotation) == pytest.approx(1.0)
    assert (fit.aligned - target).norm(dim=-1).mean() > 1e-3
    # the exact transform is recovered when there is one
    source = 0.5 * target @ ROT_Y90 + torch.tensor([1.0, 2.0, 3.0])
    fit = similarity_procrustes(source, target)
    assert torch.allclose(fit.aligned, target, atol=1e-10)
    assert float(fit.scale) == pytest.approx(2.0)
    assert torch.allclose(fit.rotation, ROT_Y90, atol=1e-10)
    # batched: one transform per leading index
    batch = similarity_procrustes(torch.stack([source, mirrored]), torch.stack([target, target]))
    assert batch.rotation.shape == (2, 3, 3)
    assert torch.allclose(batch.aligned[0], target, atol=1e-10)


def test_procrustes_is_the_least_squares_optimum():
    # Procrustes minimises the summed *squared* error; perturbing its transform must not lower it.
    target = _random_clip(10, 7, seed=4).reshape(-1, 3)
    source = 0.8 * target @ ROT_Y90 + 0.05 * _random_clip(10, 7, seed=5).reshape(-1, 3)
    fit = similarity_procrustes(source, target)
    best = float((fit.aligned - target).square().sum())
    assert best <= float((source - target).square().sum())
    g = torch.Generator().manual_seed(6)
    for _ in range(50):
        w = 1e-3 * torch.randn(3, generator=g, dtype=torch.float64)
        skew = torch.tensor([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]], dtype=torch.float64)
        rotation = torch.linalg.matrix_exp(skew) @ fit.rotation
        scale = fit.scale * (1 + 1e-3 * torch.randn((), generator=g, dtype=torch.float64))
        shift = fit.translation + 1e-3 * torch.randn(3, generator=g, dtype=torch.float64)
        moved = scale * source @ rotation.T + shift
        assert float((moved - target).square().sum()) >= best


def test_reconstruction_report_subsets():
    target = [_random_clip(5, 77, seed=6), _random_clip(9, 77, seed=7)]
    pred = [t.clone() for t in target]
    head_end = 7  # HeadEnd: in SOMA77 but not one of the SMPL-22 joints
    assert head_end not in SMPL22_IN_SOMA77
    for p in pred:
        p[:, head_end, 0] += 0.077  # 77 mm on one of 77 joints -> MPJPE-77 = 1 mm
    report = reconstruction_report(pred, target)
    assert report["mpjpe22_mm"] == pytest.approx(0.0, abs=1e-9)
    assert report["mpjpe77_mm"] == pytest.approx(1.0)
    assert report["median_mpjpe22_mm"] == pytest.approx(0.0, abs=1e-9)
    assert report["median_mpjpe77_mm"] == pytest.approx(1.0)
    assert report["pa_mpjpe22_mm"] == pytest.approx(0.0, abs=1e-6)
    # the least-squares fit spreads the one outlier over all joints: small, but not zero, and
    # (as PA-MPJPE generally may) above the unaligned mean error
    assert 0.0 < report["pa_mpjpe77_mm"] < 5.0
    assert report["num_clips"] == 2 and report["num_frames"] == 14
    assert report["root_error_mm"] == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(MotionInputError, match="77 joints"):
        reconstruction_report([t[:, :22] for t in target], [t[:, :22] for t in target])


def test_reconstruction_rejects_mismatched_inputs():
    with pytest.raises(MotionInputError, match="differs"):
        mpjpe_mm(torch.zeros(2, 3, 3), torch.zeros(3, 3, 3))
    with pytest.raises(MotionInputError, match="clips"):
        mpjpe_mm([torch.zeros(2, 3, 3)], [torch.zeros(2, 3, 3)] * 2)
    with pytest.raises(MotionInputError, match="NaN"):
        mpjpe_mm(torch.full((2, 3, 3), float("nan")), torch.zeros(2, 3, 3))
    with pytest.raises(MotionInputError, match="outside"):
        mpjpe_mm(torch.zeros(2, 3, 3), torch.zeros(2, 3, 3), joints=[5])


# --- physics ---------------------------------------------------------------------------


def _feet_clip(frames: int, fps: float, velocity: tuple[float, float, float], height: float) -> torch.Tensor:
    """A 77-joint clip: every joint high up and still, the four contact joints moving at ``velocity``."""
    clip = torch.zeros(frames, 77, 3, dtype=torch.float64)
    clip[..., 1] = 1.0
    t = torch.arange(frames, dtype=torch.float64)[:, None] / fps
    for j in CONTACT_JOINTS4:
        clip[:, j, 0] = velocity[0] * t[:, 0]
        clip[:, j, 1] = height + velocity[1] * t[:, 0]
        clip[:, j, 2] = velocity[2] * t[:, 0]
    return clip


def test_foot_skate_constant_slide():
    # 0.06 m/s in x and 0.08 m/s in z: 0.1 m/s horizontal, below the 0.15 m/s contact speed
    clip = _feet_clip(30, 30.0, (0.06, 0.0, 0.08), height=0.05)
    stats = foot_skate_stats(clip, 30.0)
    assert stats.num_contacts == stats.num_pairs == 30 * 4
    assert stats.foot_skate_m_s == pytest.approx(0.1)
    assert foot_skate_m_s(clip.numpy(), 30.0) == pytest.approx(0.1)


def test_foot_skate_counts_only_horizontal_speed():
    # a foot lifting at 0.1 m/s while still low is in contact but does not skate
    clip = _feet_clip(20, 30.0, (0.0, 0.1, 0.0), height=0.01)
    stats = foot_skate_stats(clip, 30.0)
    assert stats.num_contacts == 20 * 4
    assert stats.foot_skate_m_s == pytest.approx(0.0, abs=1e-12)


def test_foot_skate_no_contact_cases_return_zero():
    fast = _feet_clip(30, 30.0, (1.0, 0.0, 0.0), height=0.05)
    high = _feet_clip(30, 30.0, (0.1, 0.0, 0.0), height=0.5)
    for clip in (fast, high):
        stats = foot_skate_stats(clip, 30.0)
        assert stats.num_contacts == 0
        assert stats.foot_skate_m_s == 0.0


def test_foot_skate_pools_contacts_over_clips():
    a = _feet_clip(10, 30.0, (0.1, 0.0, 0.0), height=0.05)  # 40 contacts at 0.1 m/s
    b = _feet_clip(20, 30.0, (0.0, 0.0, 0.05), height=0.05)  # 80 contacts at 0.05 m/s
    fast = _feet_clip(15, 30.0, (2.0, 0.0, 0.0), height=0.05)  # none
    assert foot_skate_m_s([a, b, fast], 30.0) == pytest.approx((40 * 0.1 + 80 * 0.05) / 120)
    # custom foot joints on a small skeleton
    small = torch.zeros(10, 2, 3, dtype=torch.float64)
    small[:, 1, 0] = torch.arange(10) * 0.002  # 0.002 m per frame at 50 fps = 0.1 m/s
    assert foot_skate_m_s(small, 50.0, foot_joints=(1,)) == pytest.approx(0.1)
    with pytest.raises(MotionInputError, match="two"):
        foot_skate_m_s(small[:1], 50.0, foot_joints=(1,))


def test_jerk_of_cubic_is_six():
    fps = 30.0
    t = torch.arange(20, dtype=torch.float64) / fps
    clip = torch.zeros(20, 3, 3, dtype=torch.float64)
    clip[:, :, 0] = (t**3)[:, None]  # p = t^3 m: third derivative 6 m/s^3, exact for finite differences
    assert jerk_m_s3(clip, fps) == pytest.approx(6.0, rel=1e-9)
    # magnitude of a 3-D cubic (1, 2, 2) t^3: 6 * 3
    clip3 = (t**3)[:, None, None] * torch.tensor([1.0, 2.0, 2.0], dtype=torch.float64).expand(20, 2, 3)
    assert jerk_m_s3(clip3, fps) == pytest.approx(18.0, rel=1e-9)
    # a quadratic has no jerk; pooling a 10-frame cubic (7 terms per joint) with a 5-frame
    # still clip (2 terms per joint)
    assert jerk_m_s3((t**2)[:, None, None].expand(20, 1, 3).clone(), fps) == pytest.approx(0.0, abs=1e-6)
    still = torch.zeros(5, 3, 3, dtype=torch.float64)
    assert jerk_m_s3([clip[:10], still], fps) == pytest.approx(7 * 6.0 / 9)
    assert jerk_m_s3(clip, fps, joints=[1]) == pytest.approx(6.0, rel=1e-9)
    with pytest.raises(MotionInputError, match="four"):
        jerk_m_s3(clip[:3], fps)


# --- prediction --------------------------------------------------------------------------


def test_ade_fde_hand_computed():
    target = torch.zeros(2, 1, 3, dtype=torch.float64)  # T = 2 frames, J = 1
    pred = torch.tensor([[[0.3, 0.0, 0.0]], [[0.0, 0.0, 0.5]]], dtype=torch.float64)
    assert ade_m(pred, target) == pytest.approx(0.4)
    assert fde_m(pred, target) == pytest.approx(0.5)
    # clips of different lengths are weighed equally
    long_pred = torch.full((4, 1, 3), 0.0, dtype=torch.float64)
    long_pred[..., 1] = 0.2
    assert ade_m([pred, long_pred], [target, torch.zeros(4, 1, 3)]) == pytest.approx((0.4 + 0.2) / 2)


def test_best_of_k_picks_closest_sample_independently():
    target = torch.zeros(2, 1, 3, dtype=torch.float64)
    samples = torch.zeros(3, 2, 1, 3, dtype=torch.float64)
    samples[0, :, 0, 0] = torch.tensor([0.0, 0.4])  # ADE 0.2,  FDE 0.4
    samples[1, :, 0, 0] = torch.tensor([0.5, 0.1])  # ADE 0.3,  FDE 0.1
    samples[2, :, 0, 0] = torch.tensor([1.0, 1.0])  # ADE 1.0,  FDE 1.0
    assert best_of_k_ade_m(samples, target) == pytest.approx(0.2)
    assert best_of_k_fde_m(samples, target) == pytest.approx(0.1)
    # batch of two clips: [B, K, T, J, 3] against [B, T, J, 3]
    batch = torch.stack([samples, samples + torch.tensor([0.0, 0.3, 0.0], dtype=torch.float64)])
    targets = torch.stack([target, target + torch.tensor([0.0, 0.3, 0.0], dtype=torch.float64)])
    assert best_of_k_ade_m(batch, targets) == pytest.approx(0.2)
    with pytest.raises(MotionInputError, match="do not match"):
        best_of_k_ade_m(samples, torch.zeros(3, 1, 3))


# --- retrieval and embedding statistics ----------------------------------------------------


def test_fid_identical_sets_is_zero():
    x = torch.randn(200, 8, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    assert fid(x, x) == pytest.approx(0.0, abs=1e-9)
    # fewer samples than dimensions: a singular covariance must not give NaN
    few = x[:5]
    assert fid(few, few.numpy()) == pytest.approx(0.0, abs=1e-6)


def _with_moments(n: int, mean: torch.Tensor, cov: torch.Tensor, seed: int) -> torch.Tensor:
    """Samples whose sample mean and unbiased sample covariance are exactly ``mean`` and ``cov``."""
    z = torch.randn(n, mean.numel(), generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    z = z - z.mean(0)
    z = z @ torch.linalg.inv(torch.linalg.cholesky(torch.cov(z.T))).T  # whitened: sample cov = I
    return z @ torch.linalg.cholesky(cov).T + mean


def test_fid_of_known_gaussians_matches_closed_form():
    mu1, mu2 = torch.tensor([0.0, 1.0, 2.0]), torch.tensor([1.0, -1.0, 2.0])
    var1, var2 = torch.tensor([1.0, 4.0, 9.0]), torch.tensor([4.0, 1.0, 9.0])
    # diagonal covariances: |dmu|^2 + sum (sqrt(a) - sqrt(b))^2 = 5 + (1 + 1 + 0)
    assert frechet_distance(mu1, torch.diag(var1), mu2, torch.diag(var2)) == pytest.approx(7.0)
    x = _with_moments(50, mu1.double(), torch.diag(var1).double(), seed=1)
    y = _with_moments(70, mu2.double(), torch.diag(var2).double(), seed=2)
    assert fid(x, y) == pytest.approx(7.0, rel=1e-9)


def test_frechet_distance_non_commuting_2d():
    # for 2x2 PSD A, B: tr (AB)^{1/2} = sqrt(tr(AB) + 2 sqrt(det A det B))
    a = torch.tensor([[2.0, 1.0], [1.0, 2.0]], dtype=torch.float64)
    b = torch.tensor([[1.0, 0.0], [0.0, 3.0]], dtype=torch.float64)
    trace_sqrt = math.sqrt(float(torch.trace(a @ b)) + 2 * math.sqrt(3.0 * 3.0))
    expect = 1.0 + 4.0 + 4.0 - 2 * trace_sqrt  # |dmu|^2 = 1, tr a = 4, tr b = 4
    value = frechet_distance(torch.zeros(2), a, torch.tensor([1.0, 0.0]), b)
    assert value == pytest.approx(expect, rel=1e-12)


def test_frechet_distance_matches_scipy_sqrtm():
    linalg = pytest.importorskip("scipy.linalg")
    g = torch.Generator().manual_seed(8)
    x = torch.randn(40, 6, generator=g, dtype=torch.float64)
    y = torch.randn(60, 6, generator=g, dtype=torch.float64) @ torch.randn(
        6, 6, generator=g, dtype=torch.float64
    )
    c1, c2 = np.cov(x.numpy(), rowvar=False), np.cov(y.numpy(), rowvar=False)
    dmu = x.numpy().mean(0) - y.numpy().mean(0)
    expect = dmu @ dmu + np.trace(c1) + np.trace(c2) - 2 * np.trace(linalg.sqrtm(c1 @ c2)).real
    assert fid(x, y) == pytest.approx(float(expect), rel=1e-8)


def test_retrieval_planted_identity():
    x = torch.randn(64, 16, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    for direction in ("t2m", "m2t"):
        ranks = retrieval_ranks(x, x.clone(), direction=direction)
        assert torch.equal(ranks, torch.ones(64, dtype=torch.long))
    assert recall_at_k(ranks) == {1: 1.0, 2: 1.0, 3: 1.0, 5: 1.0, 10: 1.0}
    assert median_rank(ranks) == 1.0
    result = gallery_retrieval(x, x, repeats=3, seed=1)
    for key in ("t2m_g32_R@1", "m2t_g32_R@10", "t2m_full_R@1", "m2t_full_R@1"):
        assert result[key] == MeanStd(1.0, 0.0, result[key].n)
    assert result["t2m_g32_MedR"].mean == 1.0 and result["t2m_g32_R@1"].n == 3


def _fan(angles_deg: list[float]) -> torch.Tensor:
    a = torch.tensor(angles_deg, dtype=torch.float64) * math.pi / 180
    return torch.stack([a.cos(), a.sin()], dim=1)


def test_retrieval_known_ranks():
    # motions on a fan at 0, 10, 20, 30 degrees; every text points at 0 degrees,
    # so text i ranks motion 0 first and its own motion i at place i + 1.
    motion = _fan([0.0, 10.0, 20.0, 30.0])
    text = _fan([0.0, 0.0, 0.0, 0.0]) * torch.tensor([1.0, 2.0, 3.0, 4.0], dtype=torch.float64)[:, None]
    ranks = retrieval_ranks(text, motion, chunk_size=3)
    assert ranks.tolist() == [1, 2, 3, 4]
    assert recall_at_k(ranks, ks=(1, 2, 3)) == {1: 0.25, 2: 0.5, 3: 0.75}
    assert median_rank(ranks) == 2.5
    # motion -> text: every text has the same direction, so all tie and nobody outranks the pair
    assert retrieval_ranks(text, motion, direction="m2t").tolist() == [1, 1, 1, 1]
    # Euclidean ranking sees the different text lengths: motion 0 (unit vector at 0 deg) is
    # nearest to text 0 (length 1) only
    assert retrieval_ranks(text, motion, similarity="euclidean")[0] == 1
    # galleries of 2: [0, 1] and [2, 3]
    assert gallery_ranks(text, motion, gallery_size=2).tolist() == [1, 2, 1, 2]
    assert gallery_ranks(text[:3], motion[:3], gallery_size=2).tolist() == [1, 2]  # last row dropped


def test_retrieval_ranks_match_sorting():
    g = torch.Generator().manual_seed(3)
    text = torch.randn(50, 6, generator=g, dtype=torch.float64)
    motion = text + 0.8 * torch.randn(50, 6, generator=g, dtype=torch.float64)
    sims = torch.nn.functional.normalize(text, dim=1) @ torch.nn.functional.normalize(motion, dim=1).T
    order = sims.argsort(dim=1, descending=True)
    expect = (order == torch.arange(50)[:, None]).double().argmax(dim=1) + 1
    assert torch.equal(retrieval_ranks(text, motion, chunk_size=7), expect)
    dist = torch.cdist(text, motion)
    expect_e = (dist.argsort(dim=1) == torch.arange(50)[:, None]).double().argmax(dim=1) + 1
    assert torch.equal(retrieval_ranks(text, motion, similarity="euclidean"), expect_e)


def test_gallery_retrieval_of_unrelated_embeddings_is_chance():
    g = torch.Generator().manual_seed(4)
    text = torch.randn(3200, 8, generator=g, dtype=torch.float64)
    motion = torch.randn(3200, 8, generator=g, dtype=torch.float64)
    result = gallery_retrieval(text, motion, repeats=4, seed=0, ks=(1, 5), full=False)
    assert result["t2m_g32_R@1"].mean == pytest.approx(chance_recall_at_k(1, 32), abs=0.01)
    assert result["m2t_g32_R@5"].mean == pytest.approx(chance_recall_at_k(5, 32), abs=0.02)
    assert result["t2m_g32_MedR"].mean == pytest.approx(chance_median_rank(32), abs=1.5)
    # the paper's provenance protocol: 256 pairs per repeat, 8 galleries each
    small = gallery_retrieval(text, motion, repeats=2, sample_size=256, full=False)
    assert small["t2m_g32_R@1"].n == 2
    with pytest.raises(MotionInputError, match="multiple"):
        gallery_retrieval(text, motion, sample_size=100)


def test_chance_levels():
    assert chance_recall_at_k(1, 32) == 1 / 32
    assert chance_recall_at_k(10, 11547) == pytest.approx(8.7e-4, abs=1e-5)  # tab:ab_sem_branch
    assert chance_recall_at_k(50, 32) == 1.0
    assert chance_median_rank(32) == 16.5


def test_mm_dist_align_diversity_hand_computed():
    text = torch.tensor([[0.0, 0.0], [1.0, 0.0]])
    motion = torch.tensor([[3.0, 4.0], [1.0, 2.0]])  # distances 5 and 2
    assert mm_dist(text, motion) == pytest.approx(3.5)
    # cosines: 0 (zero text row) and 1/sqrt(5)
    assert align(text, motion) == pytest.approx(0.5 / math.sqrt(5))
    assert align(np.array([[1.0, 0.0], [0.0, 2.0]]), np.array([[2.0, 0.0], [1.0, 0.0]])) == pytest.approx(0.5)
    # any two distinct corners of an equilateral triangle of side 2 are 2 apart
    triangle = torch.tensor([[0.0, 0.0], [2.0, 0.0], [1.0, math.sqrt(3.0)]])
    assert diversity(triangle, pairs=300, seed=5) == pytest.approx(2.0)
    assert diversity(torch.tensor([[0.0, 0.0], [3.0, 4.0]]), pairs=7) == pytest.approx(5.0)
    with pytest.raises(MotionInputError, match="rows"):
        diversity(torch.zeros(1, 3))


# --- repeats -----------------------------------------------------------------------------


def test_repeat_metric_mean_std():
    values = torch.arange(10, dtype=torch.float64)
    seen: list[torch.Tensor] = []

    def metric(idx: torch.Tensor) -> float:
        seen.append(idx)
        return float(values[idx].mean())

    result = repeat_metric(metric, n_items=10, repeats=5, sample_size=4, seed=7)
    per = torch.stack([values[i].mean() for i in seen])
    assert result.mean == pytest.approx(float(per.mean()))
    assert result.std == pytest.approx(float(per.std(correction=1)))  # the sample std
    assert result.n == 5
    assert all(len(set(i.tolist())) == 4 and 0 <= int(i.min()) and int(i.max()) < 10 for i in seen)
    # same seed, same subsets
    again = repeat_metric(lambda idx: float(values[idx].mean()), 10, repeats=5, sample_size=4, seed=7)
    assert again == result
    # a constant metric has no spread; the full set has one possible mean
    assert repeat_metric(lambda idx: 3.0, 10, repeats=4, sample_size=2) == MeanStd(3.0, 0.0, 4)
    full = repeat_metric(lambda idx: float(values[idx].mean()), 10, repeats=3, sample_size=10)
    assert full == MeanStd(4.5, 0.0, 3)
    with pytest.raises(MotionInputError, match="sample_size"):
        repeat_metric(lambda idx: 0.0, 10, sample_size=256)


def test_repeat_metrics_and_mean_std():
    out = repeat_metrics(lambda idx: {"a": 1.0, "b": float(len(idx))}, 20, repeats=3, sample_size=5)
    assert out == {"a": MeanStd(1.0, 0.0, 3), "b": MeanStd(5.0, 0.0, 3)}
    ms = mean_std([1.0, 3.0])
    # the sample std (ddof = 1): sqrt(((1 - 2)^2 + (3 - 2)^2) / (2 - 1)) = sqrt(2)
    assert ms == MeanStd(2.0, math.sqrt(2.0), 2)
    assert ms.ci95 == pytest.approx(1.96 * math.sqrt(2.0) / math.sqrt(2))
    assert ms.format(2) == "2.00 ± 1.41"
    assert mean_std([2.0, 4.0, 9.0]).std == pytest.approx(float(np.std([2.0, 4.0, 9.0], ddof=1)))
    assert mean_std([5.0]) == MeanStd(5.0, 0.0, 1)  # one value: no measured spread


def test_ranks_count_distinct_items_when_captions_share_a_motion():
    import torch

    from semoco_motion.metrics.retrieval import gallery_ranks, retrieval_ranks

    # clip A has three captions (rows 0-2, its motion repeated per caption), B and C one each
    motion = torch.tensor([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    # B's caption embeds nearer to A's motion than to B's own
    text = torch.tensor([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.9, 0.1], [-1.0, 0.0]])
    clip = torch.tensor([0, 0, 0, 1, 2])
    # without groups clip A's three rows count three times against B's caption
    assert retrieval_ranks(text, motion, "t2m").tolist() == [1, 1, 1, 4, 1]
    assert retrieval_ranks(text, motion, "t2m", groups=clip).tolist() == [1, 1, 1, 2, 1]
    assert gallery_ranks(text, motion, 5, "t2m", groups=clip).tolist() == [1, 1, 1, 2, 1]
    # motion -> text: A's other captions tie with its own and never outrank it
    assert retrieval_ranks(text, motion, "m2t", groups=clip).tolist() == [1, 1, 1, 1, 1]


def test_galleries_hold_distinct_items_when_rows_share_one():
    import torch

    from semoco_motion.metrics.retrieval import gallery_retrieval

    # 40 clips with 3 captions each; captions embed exactly on their clip: perfect retrieval.
    clips = torch.nn.functional.normalize(torch.randn(40, 16), dim=-1)
    ids = torch.arange(40).repeat_interleave(3)
    res = gallery_retrieval(clips[ids], clips[ids], gallery_size=32, repeats=5, groups=ids)
    assert res["t2m_g32_R@1"].mean == 1.0 and res["m2t_g32_R@1"].mean == 1.0
    assert res["t2m_full_R@1"].mean == 1.0
    # without groups duplicates tie (never count), so this case cannot tell; a gallery of
    # 32 distinct items needs 32 items, not 32 rows
    with pytest.raises(MotionInputError, match="items"):
        gallery_retrieval(clips[ids[:60]], clips[ids[:60]], gallery_size=32, groups=ids[:60])


def test_root_error_is_the_path_that_pelvis_alignment_removes():
    """root_error_mm: the raw root position error, frame-weighted; MPJPE does not see a shifted body."""
    target = [_random_clip(4, 77, seed=8), _random_clip(12, 77, seed=9)]
    pred = [t.clone() for t in target]
    pred[0][:, :, 2] += 0.030  # the whole body 30 mm off along z in the 4-frame clip
    pred[1][:, :, 0] += 0.010  # 10 mm along x in the 12-frame clip
    report = reconstruction_report(pred, target)
    assert report["mpjpe22_mm"] == pytest.approx(0.0, abs=1e-6)
    assert report["root_error_mm"] == pytest.approx((4 * 30.0 + 12 * 10.0) / 16)


# --- label-aware galleries ------------------------------------------------------------------


def _labelled_block(n_labels: int, per_label: int) -> list[str]:
    return [f"content{i % 10}/style{i}" for i in range(n_labels) for _ in range(per_label)]


def test_a_256_clip_repeat_is_8_galleries_of_32_distinct_labels():
    from semoco_motion.metrics.retrieval import draw_galleries, plan_gallery_draw

    labels = _labelled_block(70, 4)  # 280 clips, 70 labels: like the bandai test takes
    draw = plan_gallery_draw(labels)
    assert (draw.clips_per_repeat, draw.gallery_size, draw.galleries, draw.whole_block) == (256, 32, 8, False)
    assert draw.to_dict()["chance"] == 1 / 32 and draw.to_dict()["repeats"] == 30
    g = torch.Generator().manual_seed(0)
    seen = set()
    for _ in range(20):
        galleries = draw_galleries(labels, draw, g)
        assert galleries.shape == (8, 32)
        assert len(set(galleries.flatten().tolist())) == 256  # no clip twice in a repeat
        for gallery in galleries.tolist():
            assert len({labels[i] for i in gallery}) == 32  # no label twice in a gallery
        seen.add(tuple(galleries.flatten().tolist()))
    assert len(seen) == 20  # repeats draw afresh


def test_unlabelled_clips_are_their_own_labels():
    from semoco_motion.metrics.retrieval import draw_galleries, plan_gallery_draw

    keys = [f"clip{i}" for i in range(300)]
    draw = plan_gallery_draw(keys)
    galleries = draw_galleries(keys, draw, torch.Generator().manual_seed(1))
    assert galleries.shape == (8, 32) and len(set(galleries.flatten().tolist())) == 256
    # as many whole galleries as fit when no clip count is asked for
    assert plan_gallery_draw(keys, clips_per_repeat=None).galleries == 9


def test_blocks_that_cannot_fill_the_draw_fall_back_to_whole_block_galleries():
    from semoco_motion.metrics.retrieval import draw_galleries, plan_gallery_draw

    # fewer than 256 clips
    small = [f"clip{i}" for i in range(100)]
    draw = plan_gallery_draw(small)
    assert (draw.clips_per_repeat, draw.gallery_size, draw.galleries, draw.whole_block) == (100, 100, 1, True)
    # enough clips but fewer distinct labels than the gallery size
    few = _labelled_block(20, 20)
    draw = plan_gallery_draw(few)
    assert (draw.gallery_size, draw.galleries, draw.whole_block) == (20, 1, True)
    g = torch.Generator().manual_seed(2)
    picks = set()
    for _ in range(10):
        (gallery,) = draw_galleries(few, draw, g).tolist()
        assert sorted(few[i] for i in gallery) == sorted(set(few))  # one clip of every label
        picks.add(tuple(gallery))
    assert len(picks) > 1  # the clip of each label is drawn per repeat
    # enough clips and labels, but one label holds most clips: 8 galleries cannot be filled
    skewed = ["walk/normal"] * 300 + [f"x{i}" for i in range(40)]
    assert plan_gallery_draw(skewed).whole_block
    # a content block: its gallery is all of its distinct labels (its styles)
    walk = [f"walk/{s}" for s in ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful")
            for _ in range(5)]  # fmt: skip
    content = plan_gallery_draw(walk)
    assert (content.gallery_size, content.chance, content.whole_block) == (7, 1 / 7, True)
    assert plan_gallery_draw(["a", "a", "a"]) is None  # one label: nothing to retrieve among
    with pytest.raises(MotionInputError, match="items"):
        plan_gallery_draw(small, fallback=False)


def test_gallery_retrieval_never_puts_a_same_label_clip_against_the_query():
    from semoco_motion.metrics.retrieval import gallery_retrieval

    # 40 labels, 8 clips each; every clip of a label has the label's caption (its text sits on
    # the label's centre), the clips scatter a little around it. A query's own clip then beats
    # every other label's but ties at random with its own label's clips: in random galleries a
    # same-label clip often outranks the pair, in label-aware ones never.
    g = torch.Generator().manual_seed(5)
    centres = torch.nn.functional.normalize(torch.randn(40, 16, generator=g), dim=-1)
    label = torch.arange(40).repeat_interleave(8)
    motion = centres[label] + 0.05 * torch.randn(320, 16, generator=g)
    text = centres[label]
    labels = [f"l{int(i)}" for i in label]
    res = gallery_retrieval(text, motion, repeats=5, sample_size=256, labels=labels, full=False)
    random_res = gallery_retrieval(text, motion, repeats=5, sample_size=256, full=False)
    assert res["t2m_g32_R@1"].mean == 1.0 and res["t2m_g32_R@1"].n == 5
    assert random_res["t2m_g32_R@1"].mean < 0.8
    # full-set ranks are among distinct labels: with captions on their label centre every
    # query's label ranks first
    exact = gallery_retrieval(text, motion, repeats=2, labels=labels)
    assert exact["t2m_full_R@1"].mean == 1.0
