"""Retrieval features and data, plus the synthetic captioned corpus the retrieval tests share.

``write_fake_corpus`` writes WebDataset shards in the corpus layout
(``<key>.joints.npy``, ``<key>.records.npy``, ``<key>.anchor.npy``,
``<key>.json``) from 16 scripted actions with 3 paraphrased captions each,
so a retrieval model has something learnable to align.
"""

from __future__ import annotations

import io
import json
import math
import tarfile
from pathlib import Path

import numpy as np
import pytest
import torch

from semoco_motion.kinematics import joint_positions
from semoco_motion.rotations import axis_angle_to_matrix, yaw_matrix
from semoco_motion.skeleton import soma77

ACTIONS: dict[str, list[str]] = {
    "walk_forward": ["a person walks forward", "someone walks straight ahead", "the man is walking forwards"],
    "walk_backward": ["a person walks backward", "someone steps backwards", "the man is walking backwards"],
    "run": ["a person runs forward", "someone jogs quickly ahead", "the man is running fast"],
    "side_left": ["a person sidesteps to the left", "someone shuffles sideways to the left",
                  "the man steps to his left"],
    "side_right": ["a person sidesteps to the right", "someone shuffles sideways to the right",
                   "the man steps to his right"],
    "jump": ["a person jumps up and down", "someone hops in place", "the man is jumping"],
    "squat": ["a person squats down and stands up", "someone does a squat", "the man crouches and rises"],
    "wave_right": ["a person waves with the right hand", "someone waves his right arm",
                   "the man greets with his right hand"],
    "wave_left": ["a person waves with the left hand", "someone waves her left arm",
                  "the woman greets with her left hand"],
    "raise_arms": ["a person raises both arms over the head", "someone lifts both hands up",
                   "the man puts his arms up"],
    "turn_left": ["a person turns around to the left", "someone rotates to the left", "the man turns left"],
    "turn_right": ["a person turns around to the right", "someone rotates to the right", "the man turns right"],
    "kick_right": ["a person kicks with the right leg", "someone kicks forward with the right foot",
                   "the man does a right kick"],
    "kick_left": ["a person kicks with the left leg", "someone kicks forward with the left foot",
                  "the man does a left kick"],
    "bow": ["a person bows forward", "someone bends the upper body forward", "the man takes a bow"],
    "punch": ["a person punches with the right fist", "someone throws right punches", "the man is boxing"],
}  # fmt: skip

FPS = 50.0
_L_ARM, _L_FORE, _R_ARM, _R_FORE = 12, 13, 40, 41
_L_LEG, _L_SHIN, _R_LEG, _R_SHIN = 67, 68, 72, 73


def _bump(t: torch.Tensor, centres: list[float], width: float) -> torch.Tensor:
    return sum(torch.exp(-(((t - c) / width) ** 2)) for c in centres)


def synth_joints(action: str, n: int, g: torch.Generator) -> np.ndarray:
    """SOMA77 joints ``[n, 77, 3]`` at 50 fps of one scripted action, floor at y = 0."""
    sk = soma77()
    t = torch.arange(n, dtype=torch.float32) / FPS
    dur = n / FPS
    s = 0.8 + 0.4 * float(torch.rand((), generator=g))  # speed
    a = 0.8 + 0.4 * float(torch.rand((), generator=g))  # amplitude
    phase = 6.28 * float(torch.rand((), generator=g))
    aa = 0.04 * torch.sin(6.28 * (0.3 + torch.rand(1, 77, 3, generator=g)) * t[:, None, None] + phase)
    # Jitter the upper limbs only: on the pelvis or legs it would keep the feet from ever being still.
    aa[:, :4] = 0
    aa[:, 67:] = 0
    aa[:, _L_ARM, 2] += -1.3
    aa[:, _R_ARM, 2] += 1.3
    root = torch.zeros(n, 3)
    yaw = torch.zeros(n)
    gait = torch.sin(2 * math.pi * 1.8 * s * t + phase)

    def legs(swing: float, knee: float) -> None:
        aa[:, _L_LEG, 0] += -swing * a * gait
        aa[:, _R_LEG, 0] += swing * a * gait
        aa[:, _L_SHIN, 0] += knee * a * gait.clamp(min=0)
        aa[:, _R_SHIN, 0] += knee * a * (-gait).clamp(min=0)
        aa[:, _L_ARM, 0] += 0.3 * swing * gait
        aa[:, _R_ARM, 0] += -0.3 * swing * gait

    ramp = 0.5 * (1 - torch.cos(math.pi * (t / dur).clamp(0, 1)))
    if action == "walk_forward":
        legs(0.45, 0.5)
        root[:, 2] = 1.2 * s * t
    elif action == "walk_backward":
        legs(-0.35, 0.4)
        root[:, 2] = -0.7 * s * t
    elif action == "run":
        gait = torch.sin(2 * math.pi * 2.8 * s * t + phase)
        legs(0.8, 1.2)
        root[:, 2] = 3.0 * s * t
        root[:, 1] = 0.05 * gait.abs()
    elif action in ("side_left", "side_right"):
        sign = 1.0 if action == "side_left" else -1.0
        aa[:, _L_LEG, 2] += 0.25 * a * gait.clamp(min=0)
        aa[:, _R_LEG, 2] += -0.25 * a * (-gait).clamp(min=0)
        root[:, 0] = sign * 0.6 * s * t
    elif action == "jump":
        hop = torch.sin(2 * math.pi * 1.2 * s * t + phase).clamp(min=0)
        root[:, 1] = 0.35 * a * hop
        aa[:, _L_ARM, 2] += 0.9 * hop
        aa[:, _R_ARM, 2] -= 0.9 * hop
    elif action == "squat":
        d = 0.5 * (1 - torch.cos(2 * math.pi * 0.5 * s * t))
        root[:, 1] = -0.4 * a * d
        aa[:, [_L_LEG, _R_LEG], 0] += -1.2 * a * d[:, None]
        aa[:, [_L_SHIN, _R_SHIN], 0] += 2.0 * a * d[:, None]
    elif action == "wave_right":
        aa[:, _R_ARM, 2] += -1.6
        aa[:, _R_FORE, 2] += -0.6 + 0.5 * a * torch.sin(2 * math.pi * 2.0 * s * t)
    elif action == "wave_left":
        aa[:, _L_ARM, 2] += 1.6
        aa[:, _L_FORE, 2] += 0.6 + 0.5 * a * torch.sin(2 * math.pi * 2.0 * s * t)
    elif action == "raise_arms":
        up = 0.5 * (1 - torch.cos(2 * math.pi * 0.5 * s * t))
        aa[:, _L_ARM, 2] += 2.6 * up
        aa[:, _R_ARM, 2] -= 2.6 * up
    elif action in ("turn_left", "turn_right"):
        yaw = (1.0 if action == "turn_left" else -1.0) * 1.6 * a * ramp
        legs(0.15, 0.2)
    elif action in ("kick_left", "kick_right"):
        leg, shin = (_L_LEG, _L_SHIN) if action == "kick_left" else (_R_LEG, _R_SHIN)
        k = _bump(t, [0.3 * dur, 0.75 * dur], 0.15 / s)
        aa[:, leg, 0] += -1.3 * a * k
        aa[:, shin, 0] += 0.5 * a * k
    elif action == "bow":
        k = _bump(t, [0.5 * dur], 0.35 / s)
        aa[:, 1:4, 0] += 0.35 * a * k[:, None]
    elif action == "punch":
        p = torch.sin(2 * math.pi * 1.5 * s * t + phase).clamp(min=0)[:, None]
        down = torch.tensor([0.0, 0.0, 1.3])
        fwd = torch.tensor([0.0, 1.57, 0.0])
        aa[:, _R_ARM] += (1 - p) * down + p * fwd - down
    else:
        raise ValueError(action)
    rot = axis_angle_to_matrix(aa)
    rot[:, 0] = yaw_matrix(yaw) @ rot[:, 0]
    root = root + torch.tensor(sk.offsets[0], dtype=torch.float32)
    joints = joint_positions(sk, root, rot)
    joints[..., 1] -= joints[..., 1].min()
    return joints.numpy().astype(np.float32)


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


def _add(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    tar.addfile(info, io.BytesIO(data))


def write_fake_corpus(
    root: str | Path,
    clips_per_action: dict[str, int] | None = None,
    actions: list[str] | None = None,
    seed: int = 0,
    seconds: tuple[float, float] = (2.0, 3.5),
    labelled: bool = False,
) -> Path:
    """Shards ``root/{split}/shard-000000.tar``; each clip gets 2 of its action's 3 captions.

    ``labelled``: every clip carries the labels of a labelled source (content = its action,
    style ``normal``), as a Bandai-Namco take does.
    """
    root = Path(root)
    clips_per_action = clips_per_action or {"train": 8, "val": 2, "test": 3}
    actions = actions or list(ACTIONS)
    g = torch.Generator().manual_seed(seed)
    for split, count in clips_per_action.items():
        (root / split).mkdir(parents=True, exist_ok=True)
        with tarfile.open(root / split / "shard-000000.tar", "w") as tar:
            for action in actions:
                for i in range(count):
                    n = int(
                        FPS * (seconds[0] + (seconds[1] - seconds[0]) * float(torch.rand((), generator=g)))
                    )
                    joints = synth_joints(action, n, g)
                    picks = torch.randperm(3, generator=g)[:2].tolist()
                    key = f"{split}_{action}_{i:03d}"
                    meta = {
                        "key": key,
                        "group": key,
                        "source": f"synthetic/{action}",
                        "captions": [ACTIONS[action][p] for p in picks],
                    }
                    if labelled:
                        meta["labels"] = {"content": action, "style": "normal"}
                        meta["label"] = f"{action}/normal"
                    _add(tar, f"{key}.records.npy", _npy(np.zeros((n - 1, 499), np.float32)))
                    _add(tar, f"{key}.anchor.npy", _npy(np.zeros(465, np.float32)))
                    _add(tar, f"{key}.joints.npy", _npy(joints))
                    _add(tar, f"{key}.json", json.dumps(meta).encode())
    return root


# --- tests -------------------------------------------------------------------------

from semoco_motion.retrieval.corpus import corpus_captions, iter_clips  # noqa: E402
from semoco_motion.retrieval.data import load_clips  # noqa: E402
from semoco_motion.retrieval.features import (  # noqa: E402
    FEATURE_DIM,
    FEATURE_SLICES,
    joints_to_features,
    motion_features,
    num_resampled_frames,
    resample_positions,
)


@pytest.fixture(scope="module")
def walk() -> torch.Tensor:
    return torch.from_numpy(synth_joints("walk_forward", 120, torch.Generator().manual_seed(1)))


def test_features_shape_and_slices(walk: torch.Tensor) -> None:
    feats = joints_to_features(walk, 50.0)
    assert feats.shape == (num_resampled_frames(120, 50.0), FEATURE_DIM) == (72, 186)
    assert sum(s.stop - s.start for s in FEATURE_SLICES.values()) == FEATURE_DIM
    heading = feats[:, FEATURE_SLICES["heading"]]
    assert torch.allclose(heading.norm(dim=-1), torch.ones(len(feats)), atol=1e-5)
    assert torch.allclose(heading[0], torch.tensor([1.0, 0.0]), atol=1e-5)
    assert torch.allclose(feats[0, [0, 2]], torch.zeros(2), atol=1e-5)
    # Feet planted while waving: contacts on; the scripted walk glides, so none there.
    wave = torch.from_numpy(synth_joints("wave_left", 100, torch.Generator().manual_seed(2)))
    contacts = joints_to_features(wave, 50.0)[:, FEATURE_SLICES["contacts"]]
    assert set(contacts.unique().tolist()) <= {0.0, 1.0} and contacts.mean() > 0.5


def test_features_ignore_placement_on_the_floor(walk: torch.Tensor) -> None:
    # Moving and turning the whole clip about +y leaves the features unchanged (window frame).
    moved = walk @ yaw_matrix(torch.tensor(1.1)).T + torch.tensor([3.0, 0.0, -2.0])
    assert torch.allclose(joints_to_features(walk, 50.0), joints_to_features(moved, 50.0), atol=1e-4)


def test_batched_features_match_single_clips(walk: torch.Tensor) -> None:
    batch = torch.stack([walk[:64], walk[40:104]])
    feats = joints_to_features(batch, 50.0)
    assert feats.shape == (2, 38, FEATURE_DIM)
    assert torch.allclose(feats[1], joints_to_features(walk[40:104], 50.0), atol=1e-5)


def test_resampling_keeps_linear_motion() -> None:
    x = torch.arange(51, dtype=torch.float32)[:, None, None].expand(51, 2, 3) / 50.0  # 1 m/s over 1 s
    y = resample_positions(x, 50.0, 30.0)
    assert y.shape[0] == 31
    assert torch.allclose(y[:, 0, 0], torch.arange(31) / 30.0, atol=1e-6)
    assert motion_features(torch.zeros(5, 30, 3) + torch.tensor([0.0, 0.9, 0.0])).shape == (5, FEATURE_DIM)


def test_fake_corpus_reads_back(tmp_path: Path) -> None:
    write_fake_corpus(tmp_path, {"train": 2}, actions=["walk_forward", "wave_left"])
    clips = list(iter_clips(tmp_path, "train"))
    assert [c["key"] for c in clips] == [
        "train_walk_forward_000",
        "train_walk_forward_001",
        "train_wave_left_000",
        "train_wave_left_001",
    ]
    assert clips[0]["joints"].shape[1:] == (77, 3) and len(clips[0]["captions"]) == 2
    assert len(corpus_captions(tmp_path)) == 8
    # an unlabelled clip is its own label
    assert clips[0]["label"] == clips[0]["key"] and clips[0]["labels"] == {}


def test_labelled_clips_keep_their_labels(tmp_path: Path) -> None:
    # the galleries of distinct labels (retrieval and generator evaluation) read these fields
    write_fake_corpus(tmp_path, {"test": 2}, actions=["walk_forward", "wave_left"], labelled=True)
    clips = list(iter_clips(tmp_path, "test"))
    assert [c["label"] for c in clips] == ["walk_forward/normal"] * 2 + ["wave_left/normal"] * 2
    assert clips[2]["labels"] == {"content": "wave_left", "style": "normal"}
    assert [c.label for c in load_clips(tmp_path, "test")] == [c["label"] for c in clips]
