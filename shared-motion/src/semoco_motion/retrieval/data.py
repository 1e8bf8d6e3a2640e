"""Training data for the retrieval model: random clip crops with one random caption.

Clips are read once, cut to the 30 evaluator joints and resampled to 30 fps
(a 30-joint, 30 fps copy is small: 360 bytes a frame). Features are computed
per crop, because every feature sequence is re-canonicalised at its first
frame (features.py). Text features come from the precomputed store, so no
text encoder runs during training.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import lightning as L
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset

from semoco_motion.errors import MotionInputError
from semoco_motion.retrieval.corpus import iter_clips
from semoco_motion.retrieval.features import (
    CONTACT_SLICE,
    FEATURE_DIM,
    FEATURE_FPS,
    evaluator_joints,
    motion_features,
    resample_positions,
)
from semoco_motion.retrieval.losses import normalize_caption
from semoco_motion.stats import NormStats, RunningStats
from semoco_motion.text.store import TextFeatureStore
from semoco_motion.train.loop import validation_loader
from semoco_motion.umr import MIN_FRAMES


@dataclass
class DataConfig:
    """Sampling settings.

    Attributes:
        batch_size: clips per optimisation step and process (paper: 256).
        val_batch_size: clips per validation batch (default: ``batch_size``).
        max_seconds: longest training crop (10 s, 300 frames at 30 fps).
        min_frames: clips with fewer 50 fps frames are skipped; the default,
            ``umr.MIN_FRAMES``, drops clips of fewer than two motion packets
            (paper sup:tmr-soma).
        num_workers: DataLoader worker processes.
        train_split, val_split: corpus split names.
        allow_empty_val: fit even when the validation split has no usable clip
            (no ``best.ckpt``); off, ``fit`` refuses such a corpus.
    """

    batch_size: int = 256
    val_batch_size: int | None = None
    max_seconds: float = 10.0
    min_frames: int = MIN_FRAMES
    num_workers: int = 0
    train_split: str = "train"
    val_split: str = "val"
    allow_empty_val: bool = False

    @classmethod
    def from_dict(cls, data: dict) -> DataConfig:
        known = {f.name for f in fields(cls)}
        if set(data) - known:
            raise MotionInputError(
                f"unknown data settings {sorted(set(data) - known)}; known: {sorted(known)}"
            )
        return cls(**data)

    @property
    def max_frames(self) -> int:
        """Longest crop in 30 fps frames."""
        return max(2, round(self.max_seconds * FEATURE_FPS))


@dataclass
class Clip:
    """One corpus clip as the retrieval model reads it: ``joints30 [N, 30, 3]`` at 30 fps."""

    key: str
    joints30: Tensor
    captions: list[str]
    label: str = ""  # a labelled source's "content/style"; "" = the clip is its own label
    source: str = ""


def load_clips(corpus_dir: str | Path, split: str, min_frames: int = MIN_FRAMES) -> list[Clip]:
    """Captioned clips of ``split`` with at least ``min_frames`` frames (at the corpus rate)."""
    clips = []
    for sample in iter_clips(corpus_dir, split):
        joints = torch.from_numpy(sample["joints"])
        if joints.shape[0] < min_frames or not sample["captions"]:
            continue
        j30 = resample_positions(evaluator_joints(joints).float(), sample["fps"], FEATURE_FPS)
        label = sample["label"] if sample["label"] != sample["key"] else ""
        clips.append(Clip(sample["key"], j30.contiguous(), sample["captions"], label, sample["source"]))
    return clips


def feature_stats(clips: list[Clip], max_frames: int) -> NormStats:
    """Mean / std ``[186]`` over non-overlapping crops of every clip (contacts kept 0 / 1).

    Crops of the training length, each canonicalised at its own start, match
    the distribution the model is trained on.
    """
    stats = RunningStats(FEATURE_DIM)
    for clip in clips:
        n = clip.joints30.shape[0]
        for start in range(0, max(n - 1, 1), max_frames):
            crop = clip.joints30[start : start + max_frames]
            if crop.shape[0] >= 2:
                stats.update(motion_features(crop))
    return stats.finalize(binary_channels=CONTACT_SLICE)


class ClipCaptionDataset(Dataset):
    """Item i: clip i, a crop of at most ``max_frames`` and one caption.

    Training draws the crop start and the caption at random; evaluation takes
    the first ``max_frames`` frames and the first caption.
    """

    def __init__(self, clips: list[Clip], store: TextFeatureStore, max_frames: int, train: bool) -> None:
        self.clips, self.store, self.max_frames, self.train = clips, store, max_frames, train

    def __len__(self) -> int:
        return len(self.clips)

    def __getitem__(self, i: int) -> dict:
        clip = self.clips[i]
        n = clip.joints30.shape[0]
        length = min(n, self.max_frames)
        if self.train:
            start = int(torch.randint(n - length + 1, ()))
            caption = clip.captions[int(torch.randint(len(clip.captions), ()))]
        else:
            start, caption = 0, clip.captions[0]
        return {
            "motion": motion_features(clip.joints30[start : start + length]),
            "text": self.store.get(caption).float(),
            "pooled": self.store.pooled([caption])[0],
            "caption": normalize_caption(caption),
            "key": clip.key,
        }


def _pad(seqs: list[Tensor]) -> tuple[Tensor, Tensor]:
    length = max(s.shape[0] for s in seqs)
    out = torch.zeros(len(seqs), length, seqs[0].shape[-1])
    mask = torch.zeros(len(seqs), length, dtype=torch.bool)
    for i, s in enumerate(seqs):
        out[i, : s.shape[0]] = s
        mask[i, : s.shape[0]] = True
    return out, mask


def collate(items: list[dict]) -> dict:
    """Pad motion ``[B, T, 186]`` and text ``[B, L, C]`` independently, each with a mask."""
    motion, motion_mask = _pad([it["motion"] for it in items])
    text, text_mask = _pad([it["text"] for it in items])
    return {
        "motion": motion,
        "motion_mask": motion_mask,
        "text": text,
        "text_mask": text_mask,
        "pooled": torch.stack([it["pooled"] for it in items]),
        "caption": [it["caption"] for it in items],
        "key": [it["key"] for it in items],
    }


class RetrievalDataModule(L.LightningDataModule):
    """Corpus shards + text store -> padded batches; computes the feature statistics.

    Args:
        corpus: corpus directory (``train/``, ``val/`` shards).
        text_store: feature store covering every caption of the used splits.
        config: :class:`DataConfig` or its dict.
        expected_encoder_id: refuse a store made by another text encoder.
    """

    def __init__(
        self,
        corpus: str | Path,
        text_store: str | Path,
        config: DataConfig | dict | None = None,
        expected_encoder_id: str | None = None,
    ) -> None:
        super().__init__()
        self.corpus = Path(corpus)
        self.config = config if isinstance(config, DataConfig) else DataConfig.from_dict(config or {})
        self.store = TextFeatureStore(text_store, expected_encoder_id, expected_by="the retrieval model")
        self.train_clips: list[Clip] | None = None
        self.val_clips: list[Clip] = []
        self.stats: NormStats | None = None

    def _check_captions(self, clips: list[Clip], split: str) -> None:
        missing = [c for clip in clips for c in clip.captions if c not in self.store]
        if missing:
            raise MotionInputError(
                f"{len(missing)} captions of split {split!r} are not in text store {self.store.path} "
                f"(first: {missing[0]!r}); encode the captions of corpus {self.corpus} with `semoco-motion text cache`"
            )

    def setup(self, stage: str | None = None) -> None:
        if self.train_clips is not None:
            return
        cfg = self.config
        self.train_clips = load_clips(self.corpus, cfg.train_split, cfg.min_frames)
        if not self.train_clips:
            raise MotionInputError(f"{self.corpus}: no captioned clips in split {cfg.train_split!r}")
        self._check_captions(self.train_clips, cfg.train_split)
        if (self.corpus / cfg.val_split).is_dir():
            self.val_clips = load_clips(self.corpus, cfg.val_split, cfg.min_frames)
            self._check_captions(self.val_clips, cfg.val_split)
        # Every rank computes the same statistics from the whole training split.
        self.stats = feature_stats(self.train_clips, cfg.max_frames)

    @property
    def has_val(self) -> bool:
        return bool(self.val_clips)

    def train_dataloader(self) -> DataLoader:
        ds = ClipCaptionDataset(self.train_clips, self.store, self.config.max_frames, train=True)
        world = self.trainer.world_size if self.trainer is not None else 1
        # A corpus smaller than one batch per process still trains (on smaller batches).
        per_rank = max(1, len(ds) // world)
        return DataLoader(
            ds,
            batch_size=min(self.config.batch_size, per_rank),
            shuffle=True,
            drop_last=True,
            num_workers=self.config.num_workers,
            collate_fn=collate,
            persistent_workers=self.config.num_workers > 0,
        )

    def val_dataloader(self) -> DataLoader:
        ds = ClipCaptionDataset(self.val_clips, self.store, self.config.max_frames, train=False)
        return validation_loader(
            ds,
            batch_size=self.config.val_batch_size or self.config.batch_size,
            shuffle=False,
            num_workers=self.config.num_workers,
            collate_fn=collate,
        )
