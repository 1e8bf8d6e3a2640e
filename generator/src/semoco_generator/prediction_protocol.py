"""The motion-prediction protocol: observe a prefix, encode it on its own, decode a continuation from it.

Paper sup:motion-prediction and docs/reference.md ("Motion predictor"):
observe the first 0.5 s, predict the next 2 s. At 50 fps the observed part
is frames ``0 .. 24`` (the anchor and records ``0 .. 23``: exactly 6
packets) and the prediction frames ``25 .. 124`` (records ``24 .. 123``: 25
packets). Nothing here looks at a frame after the observed ones unless it is
told to (the ground-truth future of the training targets and the codec
ceiling):

1. **Cut first.** :func:`cut_observed` takes frames ``S .. S + 4P`` of the
   motion (``P`` packets; ``1 + 4P`` frames).
2. **Canonicalise the prefix alone** (:func:`encode_prefix`): floor at the
   minimum joint height of the observed frames, origin at their first root
   position, facing +Z at their first frame (``semoco_motion.canonical``).
   Canonicalising the whole clip would put the floor at the minimum over the
   future as well (a leak).
3. **Encode the prefix alone**: UMR records and anchor of the canonical
   prefix, then the codec (an encoder packet reads about 2.4 s of records
   around it, so packets cut from a whole clip's encoding would carry the
   future).
4. **Decode prefix + continuation together** (:func:`decode_continuation`):
   the prefix packets and the predicted ones are decoded as one sequence and
   materialised from the OBSERVED anchor (paper Sec. 3.1: prediction keeps the
   observed anchor), in the prefix's canonical frame, then put back into the
   clip's world frame by undoing step 2.

World frame of scoring: predictions are mapped back into the frame the clip
came in (for a corpus clip, the corpus's canonical frame; for a file, its
resampled world placement) and compared there with the ground-truth joints.
Steps 2 and 4 are one rigid motion (a yaw and a translation) and its
inverse, so the distances are those of the prefix frame as well; what
matters is that prediction and ground truth share one frame and that the
frame is fixed by the observed frames only.

Training targets (:func:`future_codes`) and the codec ceiling use the SAME
prefix frame: the window (prefix + future) is moved by the prefix's
canonicalisation (not canonicalised itself) and encoded in one piece; its
packets after the ``P`` prefix packets are the future a perfect predictor
would emit.

Baselines (:func:`zero_velocity`, :func:`constant_velocity`) act on the
observed joint positions: hold the last observed pose and position, or
continue every joint (root included) with its velocity between the last two
observed frames.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import torch
from torch import Tensor

from semoco_motion.canonical import CanonicalAnchor, canonicalize
from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.rotations import yaw_matrix
from semoco_motion.skeleton import SMPL22_IN_SOMA77, get_skeleton
from semoco_motion.stats import NormStats
from semoco_motion.umr import MIN_FRAMES, encode_umr, materialize_motion
from semoco_tokenizer.inference import denormalise, encode_records
from semoco_tokenizer.models import SeMoCo

#: The protocol's defaults (reference.md "Motion predictor"): observe 0.5 s, predict 2 s.
OBSERVE_SECONDS = 0.5
PREDICT_SECONDS = 2.0
#: Start points inside a clip for the "inside" evaluation, in seconds.
START_EVERY_SECONDS = 2.5
#: Joint subsets the errors are reported on.
JOINT_SETS: dict[str, tuple[int, ...] | None] = {"smpl22": SMPL22_IN_SOMA77, "all77": None}
#: The joints on which :func:`consensus_sample` compares samples: the body (the fingers follow the wrists).
CONSENSUS_JOINTS = "smpl22"


def observe_frames(seconds: float, fps: float, downsample: int = 4) -> int:
    """Observed frames for ``seconds``: ``1 + downsample * k`` (anchor + whole packets), k >= 2.

    Raises:
        MotionInputError: ``seconds`` does not come out as whole packets, or under two packets.
    """
    frames = round(float(seconds) * fps)
    if abs(frames - float(seconds) * fps) > 1e-6 * fps or (frames - 1) % downsample:
        raise MotionInputError(
            f"observe {seconds:g} s is {float(seconds) * fps:g} frames at {fps:g} fps; it must come out as "
            f"1 + {downsample} k frames (the anchor and whole packets), e.g. {(1 + 6 * downsample) / fps:g} s"
        )
    if frames < MIN_FRAMES:
        raise MotionInputError(
            f"observe {seconds:g} s is {frames} frames; the codec needs at least {MIN_FRAMES} (two packets)"
        )
    return frames


def cut_observed(motion: Motion, start: int, frames: int) -> Motion:
    """Frames ``start .. start + frames - 1`` of ``motion``: the observed part, cut before anything else."""
    if start < 0 or start + frames > motion.num_frames:
        raise MotionInputError(
            f"{motion.source or 'motion'}: {motion.num_frames} frames; cannot observe frames "
            f"{start} .. {start + frames - 1}"
        )
    return motion.slice(start, start + frames)


# --- frames of reference --------------------------------------------------------------------


def _frame_transform(canonical: CanonicalAnchor, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    rot = yaw_matrix(torch.tensor(float(canonical.yaw_rad), dtype=torch.float64)).to(dtype)
    ox, oz = canonical.origin_xz_m
    return rot, torch.tensor([ox, canonical.floor_height_m, oz], dtype=dtype)


def to_prefix_frame(motion: Motion, canonical: CanonicalAnchor) -> Motion:
    """Move a motion by the prefix's canonicalisation (the same rigid motion ``canonicalize`` applied)."""
    rot, shift = _frame_transform(canonical, motion.root_translation.dtype)
    local = motion.local_rotations.clone()
    local[:, 0] = rot @ local[:, 0]
    root = (motion.root_translation - shift) @ rot.T
    return Motion(motion.skeleton, motion.fps, root, local, list(motion.captions), motion.source)


def to_world(motion: Motion, canonical: CanonicalAnchor) -> Motion:
    """Undo :func:`to_prefix_frame`: a motion of the prefix frame in the clip's world frame."""
    rot, shift = _frame_transform(canonical, motion.root_translation.dtype)
    local = motion.local_rotations.clone()
    local[:, 0] = rot.T @ local[:, 0]
    root = motion.root_translation @ rot + shift
    return Motion(motion.skeleton, motion.fps, root, local, list(motion.captions), motion.source)


def joints_to_world(joints: Tensor, canonical: CanonicalAnchor) -> Tensor:
    """Joint positions ``[..., J, 3]`` of the prefix frame in the world frame."""
    rot, shift = _frame_transform(canonical, joints.dtype)
    return joints @ rot + shift


# --- the prefix -------------------------------------------------------------------------------


@dataclass
class ObservedPrefix:
    """An observed prefix, encoded on its own.

    Attributes:
        motion: the observed frames in the world frame ``[1 + 4P frames]``.
        canonical: the prefix's canonicalisation (from the observed frames only).
        anchor: the observed anchor ``[465]`` (frame 0 of the prefix, prefix frame).
        records: UMR records of the canonical prefix ``[4P, 499]``.
        codes: its packets ``[P, 16]`` long.
    """

    motion: Motion
    canonical: CanonicalAnchor
    anchor: Tensor
    records: Tensor
    codes: Tensor

    @property
    def packets(self) -> int:
        return int(self.codes.shape[0])


def encode_prefix(codec: SeMoCo, stats: NormStats, observed: Motion) -> ObservedPrefix:
    """Canonicalise the observed frames alone and encode them with the codec (see the module docstring).

    Args:
        observed: ``1 + 4P`` frames at the codec's frame rate, in any world placement.
    """
    down = codec.config.downsample
    if (observed.num_frames - 1) % down or observed.num_frames < MIN_FRAMES:
        raise MotionInputError(
            f"{observed.source or 'motion'}: {observed.num_frames} observed frames; need 1 + {down} k, k >= 2"
        )
    canonical_motion, canonical = canonicalize(observed)
    umr = encode_umr(canonical_motion)
    codes = encode_records(codec, stats, umr.records)
    return ObservedPrefix(observed, canonical, umr.anchor.float(), umr.records.float(), codes.long())


def future_codes(codec: SeMoCo, stats: NormStats, prefix: ObservedPrefix, window: Motion) -> Tensor:
    """Ground-truth packets after the prefix: the window encoded with its prefix, in the prefix frame.

    Args:
        window: frames ``S .. S + 4(P + F)`` of the clip (the observed frames first), world frame.

    Returns:
        ``[F, 16]`` long: packets ``P .. P + F - 1`` of the window's encoding.
    """
    down = codec.config.downsample
    records = window.num_frames - 1
    if records % down or records <= down * prefix.packets:
        raise MotionInputError(
            f"{window.source or 'motion'}: a window of {window.num_frames} frames is not the prefix plus whole packets"
        )
    umr = encode_umr(to_prefix_frame(window, prefix.canonical))
    return encode_records(codec, stats, umr.records)[prefix.packets :].long()


# --- decoding ---------------------------------------------------------------------------------


def records_to_world(records: Tensor, prefix: ObservedPrefix, skeleton_name: str = "soma77") -> Motion:
    """Records ``[4(P + F), 499]`` of prefix + continuation -> Motion from the observed anchor, world frame."""
    skeleton = get_skeleton(skeleton_name)
    motion = materialize_motion(records.float(), prefix.anchor, skeleton, prefix.motion.fps)
    return to_world(motion, prefix.canonical)


@torch.no_grad()
def decode_continuation(
    codec: SeMoCo, stats: NormStats, prefix: ObservedPrefix, future: Tensor | list[Tensor]
) -> list[Motion]:
    """Prefix packets + each continuation ``[F, 16]``, decoded TOGETHER, materialised from the observed anchor.

    Continuations of one length are decoded as one batch. Returns one Motion per
    continuation, ``1 + 4(P + F)`` frames in the world frame (frame 0 = the first observed frame).
    """
    futures = [future] if isinstance(future, Tensor) else list(future)
    device = next(codec.parameters()).device
    out: list[Motion | None] = [None] * len(futures)
    order = sorted(range(len(futures)), key=lambda i: int(futures[i].shape[0]))
    for _, group in itertools.groupby(order, key=lambda i: int(futures[i].shape[0])):
        idx = list(group)
        codes = torch.stack([torch.cat([prefix.codes, futures[i].long().cpu()]) for i in idx]).to(device)
        records = denormalise(codec.decode(codes), stats).cpu()  # [G, 4(P + F), 499]
        for row, i in enumerate(idx):
            out[i] = records_to_world(records[row], prefix, codec.config.skeleton)
    return [m for m in out if m is not None]


# --- baselines and diversity ----------------------------------------------------------------------


def zero_velocity(observed_joints: Tensor, frames: int) -> Tensor:
    """Hold the last observed pose and position: ``[N_obs, J, 3] -> [frames, J, 3]``."""
    return observed_joints[-1:].expand(frames, -1, -1).clone()


def constant_velocity(observed_joints: Tensor, frames: int) -> Tensor:
    """Continue every joint with its last observed velocity: ``x_{N-1} + k (x_{N-1} - x_{N-2})``, k = 1..frames."""
    last, velocity = observed_joints[-1], observed_joints[-1] - observed_joints[-2]
    k = torch.arange(1, frames + 1, dtype=observed_joints.dtype)[:, None, None]
    return last[None] + k * velocity[None]


def pairwise_distances(samples: Tensor) -> Tensor:
    """Mean joint distance (metres, over frames and joints) between every two samples: ``[K, T, J, 3] -> [K, K]``."""
    x = samples.double()
    return (x[:, None] - x[None]).norm(dim=-1).mean(dim=(-2, -1))


def average_pairwise_distance(samples: Tensor) -> float:
    """APD in metres: the mean over sample pairs ``i != j`` of their mean joint distance, ``[K, T, J, 3]``.

    The diversity figure of stochastic prediction (DLow and after), here in
    ADE's units (mean per-joint distance over the predicted frames) so that it
    compares with ADE directly. 0 for a single sample.
    """
    k = samples.shape[0]
    if k < 2:
        return 0.0
    return float(pairwise_distances(samples).sum() / (k * (k - 1)))


def consensus_sample(samples: Tensor) -> int:
    """Index of the medoid of ``samples [K, T, 77, 3]``: the sample whose summed distance to the others
    (:func:`pairwise_distances` on the :data:`CONSENSUS_JOINTS`) is smallest; the lowest index on a
    tie, 0 for one sample.

    The model's single prediction when one is wanted: a real sample (a motion the model drew, not an
    average of poses), chosen from the samples alone, without the ground truth. Where the future is
    open (which action, which direction), a random sample pays for the spread of the K futures;
    the medoid sits where most of them agree.
    """
    if samples.shape[0] < 2:
        return 0
    return int(pairwise_distances(select_joints(samples, CONSENSUS_JOINTS)).sum(dim=1).argmin())


def select_joints(joints: Tensor, subset: str) -> Tensor:
    """``[..., 77, 3]`` -> the named subset of :data:`JOINT_SETS`."""
    idx = JOINT_SETS[subset]
    return joints if idx is None else joints[..., list(idx), :]


__all__ = ["CONSENSUS_JOINTS", "JOINT_SETS", "OBSERVE_SECONDS", "PREDICT_SECONDS", "START_EVERY_SECONDS", "ObservedPrefix",
           "average_pairwise_distance", "consensus_sample", "constant_velocity", "cut_observed", "decode_continuation",
           "encode_prefix", "future_codes", "joints_to_world", "observe_frames", "pairwise_distances", "records_to_world",
           "select_joints", "to_prefix_frame", "to_world", "zero_velocity"]  # fmt: skip
