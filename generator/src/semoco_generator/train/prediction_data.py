"""Training data of the motion predictor: windows of corpus clips whose prefix is encoded on its own.

Why a cache of its own. The packet cache of whole clips (``semoco-tokenizer
cache``) cannot serve prediction: an encoder packet reads about 2.4 s of
records around it, so the first packets of a whole clip carry its future, and
they sit in the whole clip's canonical frame (floor from the whole clip). A
predictor trained on them would meet other prefixes at test time.
``semoco-generator prepare-prediction`` therefore cuts every training window
exactly as the test protocol does (:mod:`semoco_generator.prediction_protocol`)::

    clip frames  S .. S+24 | S+25 ...                 (observe 0.5 s = 1 + 4 x 6 frames)
    prefix       cut, canonicalised alone, encoded alone          -> prefix.npy [6, 16]
    window       moved by the prefix's canonicalisation, encoded   -> future.npy [F, 16]
                 in one piece; its packets after the 6th
    anchor       the observed anchor (prefix frame)                -> anchor.npy [465]

Start points S every ``stride_seconds`` (1 s by default; 0 included) while
the observed part and at least one future packet fit; the future runs to the
clip's end in whole packets, capped at ``max_future_seconds``. Only the train
and val splits are read (the test split is never used for training); the
output is ``predpackets/{split}/shard-NNNNNN.tar`` and ``meta.json`` (codec
id, codebook sizes, observe window, counts, shard list), written into a
staging folder and renamed into place when complete.

:class:`PredictionStream` reuses the generator's stream
(:class:`semoco_generator.train.data.PacketTextStream`: seeded shuffle, length
buckets, split by rank and worker, resumable position, equal validation
steps across ranks) with examples of ``[prefix | future]`` packets and no
text. A batch holds the generator's keys (``codes``, ``code_mask``,
``eos_target``, ``eos_mask``, ``lengths``, ``keys``) plus ``loss_mask``
(``code_mask`` without the prefix: no loss on the observed packets, paper
sup:motion-prediction) and ``prefix_packets``; the EOS positions of the prefix (states that
predict prefix packets) are masked out as well. A window longer than
``max_packets`` is cut at its end and gets no EOS target.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch

from semoco_generator.options import PrepareOptions
from semoco_generator.prediction_protocol import (
    cut_observed,
    encode_prefix,
    future_codes,
    observe_frames,
)
from semoco_generator.train.data import (
    PacketDataModule,
    PacketTextStream,
    eos_targets,
    split_packet_shards,
)
from semoco_motion.atomic import atomic_write_text, read_json
from semoco_motion.corpus.reader import corpus_shards, decode_member, iter_samples, load_manifest
from semoco_motion.corpus.shards import ShardWriter, json_bytes, npy_bytes
from semoco_motion.corpus.stream import limited, tar_samples
from semoco_motion.errors import MotionInputError
from semoco_motion.skeleton import get_skeleton
from semoco_motion.umr import materialize_motion

PREDICTION_META_FORMAT = "semoco-prediction-packets/1"
PREDICTION_SAMPLE_FORMAT = "semoco-prediction-sample/1"
#: Start points of the training windows, seconds apart.
STRIDE_SECONDS = 1.0
#: The predictor's context (reference.md "Motion predictor": 2,048 packets).
CONTEXT_PACKETS = 2048


def clip_motion(sample: dict[str, Any], skeleton_name: str = "soma77"):
    """A corpus sample's Motion (its canonical frame) from its records and anchor."""
    records = torch.from_numpy(np.asarray(sample["records"], dtype=np.float32))
    anchor = torch.from_numpy(np.asarray(sample["anchor"], dtype=np.float32))
    fps = float(sample["meta"].get("fps", 50.0))
    motion = materialize_motion(records, anchor, get_skeleton(skeleton_name), fps)
    motion.source = sample["key"]
    return motion


def window_starts(frames: int, observed: int, stride: int, downsample: int = 4) -> list[int]:
    """Start frames ``0, stride, 2 stride, ...`` whose observed part plus one packet fit in ``frames``."""
    return list(range(0, max(0, frames - observed - downsample + 1), max(1, stride)))


def read_prediction_meta(directory: str | Path) -> dict[str, Any]:
    """``meta.json`` of a prediction cache.

    Raises:
        MotionInputError: no meta.json, or not a prediction cache.
    """
    path = Path(directory) / "meta.json"
    meta = read_json(
        path,
        missing=f"{directory}: no meta.json (make it with `semoco-generator prepare-prediction --codec DIR "
        "--corpus DIR --out DIR`)",
        fmt=PREDICTION_META_FORMAT,
    )
    return meta


def prepare_prediction(options: PrepareOptions) -> dict[str, Any]:
    """Write the prediction cache (see the module docstring); return its meta.

    ``options.source_strides`` (``{source: seconds}``) gives the clips of a source their own stride: a
    few real recordings cut every packet instead of every ``stride_seconds`` give the predictor
    as many real prefixes as their length allows (each start a different phase of the motion),
    so that they weigh beside hundreds of synthetic clips. Only the train split: validation
    keeps ``stride_seconds``, so that its loss (which picks the checkpoint) weighs the sources
    as the corpus does, as the codec's oversampling leaves validation alone.

    Raises:
        MotionInputError: a missing codec or corpus, an output that exists without ``overwrite``, an
            observed length that is not whole packets (the ranges: :class:`~semoco_generator.options.PrepareOptions`).
    """
    from semoco_tokenizer.corpus_pass import clip_progress, manifest_sha256, shard_samples
    from semoco_tokenizer.inference import load_codec

    o = options
    codec_dir, corpus_dir, out_dir, splits, device = o.codec_dir, o.corpus_dir, o.out_dir, o.splits, o.device
    observe_seconds, stride_seconds, source_strides = o.observe_seconds, o.stride_seconds, o.source_strides
    max_future_seconds, max_clips, shard_mb = o.max_future_seconds, o.max_clips, o.shard_mb
    out = Path(out_dir)
    if out.exists() and not o.overwrite:
        raise MotionInputError(f"{out}: exists, and overwrite is off")
    if not Path(codec_dir).is_dir():
        raise MotionInputError(f"{codec_dir}: no such codec directory")
    codec, stats, codec_meta = load_codec(codec_dir, device)
    config = codec.config
    fps, down = float(config.fps), int(config.downsample)
    observed = observe_frames(observe_seconds, fps, down)
    prefix_packets = (observed - 1) // down
    cap = CONTEXT_PACKETS - prefix_packets
    if max_future_seconds is not None:
        cap = min(cap, max(1, int(max_future_seconds * fps) // down))
    stride = max(1, round(stride_seconds * fps))
    strides = {k: max(1, round(v * fps)) for k, v in source_strides.items()}
    manifest = load_manifest(corpus_dir)
    todo = {s: corpus_shards(corpus_dir, s) for s in splits if manifest.get("shards", {}).get(s)}
    if "train" not in todo:
        raise MotionInputError(f"{corpus_dir}: the corpus has no train split")

    staging = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    counts: dict[str, dict[str, int]] = {}
    shards: dict[str, list[dict]] = {}
    skipped: list[dict] = []
    try:
        for split, corpus_split in todo.items():
            n_clips = n_windows = n_packets = 0
            bar = clip_progress(shard_samples(corpus_dir, corpus_split), f"prepare-prediction {split}")
            with bar, ShardWriter(staging / split, int(shard_mb * 2**20), root=staging) as writer:
                for sample in iter_samples(corpus_split, with_joints=False):
                    bar.update()
                    if max_clips is not None and n_clips >= max_clips:
                        break
                    motion = clip_motion(sample, config.skeleton)
                    source = str(sample["meta"].get("source", ""))
                    starts = window_starts(
                        motion.num_frames,
                        observed,
                        strides.get(source, stride) if split == "train" else stride,
                        down,
                    )
                    if not starts:
                        skipped.append({"split": split, "key": sample["key"], "frames": motion.num_frames,
                                        "reason": f"shorter than {observed} observed frames + one packet"})  # fmt: skip
                        continue
                    n_clips += 1
                    for start in starts:
                        whole = (motion.num_frames - start - observed) // down
                        future = min(whole, cap)
                        prefix = encode_prefix(codec, stats, cut_observed(motion, start, observed))
                        window = motion.slice(start, start + observed + down * future)
                        codes = future_codes(codec, stats, prefix, window)
                        key = f"{sample['key']}-s{start:06d}"
                        info = {"format": PREDICTION_SAMPLE_FORMAT, "key": key, "clip": sample["key"],
                                "start_frame": start, "observed_frames": observed, "prefix_packets": prefix.packets,
                                "future_packets": int(codes.shape[0]), "truncated": future < whole,
                                "source": source, "group": sample["meta"].get("group", ""),
                                "split": split, "codec_id": codec_meta["codec_id"],
                                "canonical": prefix.canonical.to_dict()}  # fmt: skip
                        writer.write(key, {"prefix.npy": npy_bytes(prefix.codes.numpy().astype(np.int16)),
                                           "future.npy": npy_bytes(codes.numpy().astype(np.int16)),
                                           "anchor.npy": npy_bytes(prefix.anchor.numpy().astype(np.float32)),
                                           "json": json_bytes(info)})  # fmt: skip
                        n_windows += 1
                        n_packets += prefix.packets + int(codes.shape[0])
            counts[split] = {"clips": n_clips, "windows": n_windows, "packets": n_packets}
            shards[split] = [s.to_dict() for s in writer.shards]
        if not counts.get("train", {}).get("windows"):
            raise MotionInputError(f"{corpus_dir}: no train clip is long enough for a prediction window")
        meta = {
            "format": PREDICTION_META_FORMAT,
            "codec": {"id": codec_meta["codec_id"], "weights_sha256": codec_meta["weights_sha256"],
                      "dir": str(codec_dir)},
            "corpus": {"dir": str(corpus_dir), "manifest_sha256": manifest_sha256(corpus_dir)},
            "num_codes": config.num_codes,
            "columns": codec_meta["packet"]["columns"],
            "codebook_sizes": [config.codebook_size] * config.num_codes,
            "packet_rate": config.packet_rate,
            "record_fps": fps,
            "downsample": down,
            "dtype": "int16",
            "observe": {"seconds": float(observe_seconds), "frames": observed, "packets": prefix_packets},
            "stride_seconds": float(stride_seconds),
            "source_stride_seconds": {k: float(v) for k, v in source_strides.items()},
            "max_future_packets": cap,
            "rule": "prefix cut, canonicalised and encoded alone; window moved by the prefix's "
            "canonicalisation and encoded in one piece, packets after the prefix = future",
            "counts": counts,
            "skipped": skipped,
            "shards": shards,
        }  # fmt: skip
        atomic_write_text(staging / "meta.json", json.dumps(meta, indent=1) + "\n")
        if out.exists():
            shutil.rmtree(out)
        os.replace(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return meta


# --- the stream -------------------------------------------------------------------------------


def iter_prediction_shard(shard: str) -> Iterator[tuple[str, np.ndarray, np.ndarray, dict[str, Any]]]:
    """``(key, prefix int16 [P, 16], future int16 [F, 16], json)`` of every window of one shard."""
    yield from (w[:4] for w in iter_prediction_windows([shard]))


def iter_prediction_windows(shards: list[str]) -> Iterator[tuple[str, np.ndarray, np.ndarray, dict, str]]:
    """``(key, prefix, future, json, shard)`` of every window of ``shards`` (one WebDataset pipeline:
    :func:`~semoco_motion.corpus.stream.tar_samples`, local paths, URLs or ``pipe:`` commands)."""
    for raw in tar_samples(shards):
        yield (str(raw["__key__"]).rsplit("/", 1)[-1], decode_member(raw, "prefix.npy"),
               decode_member(raw, "future.npy"), decode_member(raw, "json"), str(raw["__url__"]))  # fmt: skip


class PredictionStream(PacketTextStream):
    """Batches of ``[prefix | future]`` windows without text (see the module docstring).

    Args as :class:`~semoco_generator.train.data.PacketTextStream`, without the text store.
    """

    META_FORMAT = PREDICTION_META_FORMAT

    def __init__(
        self, packet_dir: str | Path, split: str, batch_size: int, codec_id: str, **kwargs: Any
    ) -> None:
        super().__init__(packet_dir, split, None, batch_size, codec_id, **kwargs)  # type: ignore[arg-type]

    def _examples(self, epoch: int, worker: int, num_workers: int) -> Iterator[dict]:
        shards, clips = self._share(epoch, worker, num_workers)
        for key, prefix, future, info, shard in limited(iter_prediction_windows(shards), clips):
            if info.get("codec_id", self.codec_id) != self.codec_id:
                raise MotionInputError(
                    f"{shard}: window {key!r} holds packets of codec {info.get('codec_id')!r}, but the "
                    f"predictor trains on codec {self.codec_id!r}"
                )
            codes = np.concatenate([prefix, future])
            stop = min(int(codes.shape[0]), self.max_packets)
            if stop <= prefix.shape[0]:
                raise MotionInputError(
                    f"{shard}: window {key!r}: max_packets {self.max_packets} leaves no room after "
                    f"its {prefix.shape[0]} observed packets"
                )
            yield {"key": key, "codes": codes[:stop], "length": stop, "start": 0, "caption": "",
                   "truncated": stop < codes.shape[0] or bool(info.get("truncated", False)),
                   "prefix": int(prefix.shape[0])}  # fmt: skip

    def collate(self, examples: list[dict]) -> dict[str, Any]:
        """Pad a batch of windows; the prefix gets no loss and no EOS target."""
        b = len(examples)
        lengths = torch.tensor([e["length"] for e in examples])
        prefix = torch.tensor([e["prefix"] for e in examples])
        t = int(lengths.max())
        codes = torch.zeros(b, t, examples[0]["codes"].shape[1], dtype=torch.long)
        for i, e in enumerate(examples):
            codes[i, : e["length"]] = torch.from_numpy(e["codes"].astype(np.int64))
        steps = torch.arange(t)[None]
        code_mask = steps < lengths[:, None]
        truncated = torch.tensor([e["truncated"] for e in examples])
        eos_target, eos_mask = eos_targets(lengths, truncated, t + 1)
        # states h_0 .. h_{P-1} predict observed packets: no EOS term there either
        eos_mask &= torch.arange(t + 1)[None] >= prefix[:, None]
        return {
            "codes": codes,
            "code_mask": code_mask,
            "loss_mask": code_mask & (steps >= prefix[:, None]),
            "eos_target": eos_target,
            "eos_mask": eos_mask,
            "lengths": lengths,
            "prefix_packets": prefix,
            "start": torch.zeros(b, dtype=torch.long),
            "keys": [e["key"] for e in examples],
        }


class PredictionDataModule(PacketDataModule):
    """Predictor training batches from a prediction cache (train split) and validation batches (val split).

    Args:
        prediction_dir: a cache written by ``semoco-generator prepare-prediction``.
        batch_size, val_batch_size, num_workers, shuffle_buffer, bucket_batches, seed: as
            :class:`~semoco_generator.train.data.PacketDataModule`.
        max_packets: longest window in packets, prefix included (reference.md: context 2,048).
        codec_id: the packets' codec; None takes (and records) the one ``meta.json`` names.
        train_split, val_split: split names (never the test split).
    """

    SHARDS_HINT = "`semoco-generator prepare-prediction --shard-mb`"
    META_FORMAT = PREDICTION_META_FORMAT

    def __init__(
        self,
        prediction_dir: str,
        batch_size: int = 32,
        val_batch_size: int | None = None,
        num_workers: int = 0,
        max_packets: int = CONTEXT_PACKETS,
        codec_id: str | None = None,
        shuffle_buffer: int = 1000,
        bucket_batches: int = 16,
        seed: int = 3407,
        train_split: str = "train",
        val_split: str = "val",
    ) -> None:
        L.LightningDataModule.__init__(self)
        if "test" in (train_split, val_split):
            raise MotionInputError("the predictor never trains or selects on the test split")
        self.packet_dir = str(prediction_dir)
        self.meta = read_prediction_meta(prediction_dir)
        found = str(self.meta["codec"]["id"])
        if codec_id is not None and codec_id != found:
            raise MotionInputError(
                f"{prediction_dir}: windows of codec {found!r}, but the predictor config names codec "
                f"{codec_id!r}; prepare them with that codec (or set data.codec_id: null)"
            )
        self.codec_id = found
        self.store, self.text_store, self.text_encoder_id = None, None, None
        self.text_dim, self.max_text_tokens = None, None
        self.codebook_sizes = [int(k) for k in self.meta["codebook_sizes"]]
        self.batch_size = batch_size
        self.val_batch_size = val_batch_size or batch_size
        self.num_workers = num_workers
        self.max_packets, self.uncaptioned = int(max_packets), "none (no text)"
        self.caption_sampling = "none (no text)"
        self.shuffle_buffer, self.bucket_batches, self.seed = shuffle_buffer, bucket_batches, seed
        self.train_split, self.val_split = train_split, val_split
        split_packet_shards(prediction_dir, train_split, self.META_FORMAT)
        self._positions: dict[int, tuple[int, int, int]] = {}
        self._resume: dict[int, tuple[int, int]] = {}
        self._batches = 0

    def packet_info(self) -> dict[str, Any]:
        """What an export records: codec, packet meta and the observe window the predictor trained with."""
        keep = ("format", "codec", "num_codes", "columns", "codebook_sizes", "packet_rate", "record_fps",
                "downsample", "dtype", "observe", "stride_seconds", "max_future_packets", "corpus")  # fmt: skip
        return {"dir": self.packet_dir, **{k: self.meta[k] for k in keep if k in self.meta}}

    def _stream(self, split: str, train: bool, start: dict | None = None) -> PredictionStream:
        return PredictionStream(
            self.packet_dir, split, self.batch_size if train else self.val_batch_size, self.codec_id,
            train=train, max_packets=self.max_packets, seed=self.seed, shuffle_buffer=self.shuffle_buffer,
            bucket_batches=self.bucket_batches, start=start,
        )  # fmt: skip


__all__ = ["CONTEXT_PACKETS", "PREDICTION_META_FORMAT", "PredictionDataModule", "PredictionStream",
           "clip_motion", "iter_prediction_shard", "prepare_prediction", "read_prediction_meta",
           "window_starts"]  # fmt: skip
