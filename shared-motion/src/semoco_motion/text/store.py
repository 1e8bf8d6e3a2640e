"""Text feature store: every unique caption encoded once, token features in fp16.

Layout of a store directory::

    store.json              format, encoder_id, width, max_tokens, and per chunk
                            its file name and the caption keys in row order
    chunk-00000.safetensors features fp16 [T, C]  (the valid tokens of all rows,
                                                   concatenated)
                            offsets  int64 [n + 1] (row i = features[offsets[i]:offsets[i+1]])
                            pooled   fp32 [n, C]   (masked mean of the tokens, for
                                                   near-duplicate caption tests)

A caption's key is the SHA-256 of its exact UTF-8 text (:func:`caption_key`).
Stores grow: caching a corpus into an existing store encodes only the
captions it lacks, and only when the encoder id matches. Readers open chunks
lazily through memory-mapped ``safe_open``, so a store larger than memory
(2,048-D Flan-T5-XL tokens of a large corpus) still serves random lookups.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file
from torch import Tensor

from semoco_motion.atomic import atomic_path, atomic_write_text, read_json
from semoco_motion.errors import MotionInputError
from semoco_motion.text.encoders import TextEncoder

STORE_FORMAT = "semoco-textstore/1"
INDEX_NAME = "store.json"
_FP16_MAX = 65504.0


def caption_key(caption: str) -> str:
    """Store key of a caption: 32 hex digits of the SHA-256 of its exact text."""
    return hashlib.sha256(caption.encode("utf-8")).hexdigest()[:32]


class TextStoreMismatchError(MotionInputError):
    """A store made by one text encoder was offered to a user of another."""


class TextFeatureStore:
    """Read access to a store directory.

    Args:
        path: the store directory.
        expected_encoder_id: when given, refuse a store made by any other encoder.
        expected_by: who expects that id (named in the error message).
    """

    def __init__(
        self, path: str | Path, expected_encoder_id: str | None = None, expected_by: str = "the caller"
    ) -> None:
        self.path = Path(path)
        index_path = self.path / INDEX_NAME
        index = read_json(
            index_path,
            missing=f"{self.path}: not a text feature store (no {INDEX_NAME}); make one with "
            "`semoco-motion text cache`",
            fmt=STORE_FORMAT,
        )
        self.encoder_id: str = index["encoder_id"]
        self.width: int = int(index["width"])
        self.max_tokens: int = int(index["max_tokens"])
        self._chunks: list[str] = [c["file"] for c in index["chunks"]]
        self._rows: dict[str, tuple[int, int]] = {}
        for ci, chunk in enumerate(index["chunks"]):
            for row, key in enumerate(chunk["keys"]):
                self._rows[key] = (ci, row)
        self._handles: dict[int, object] = {}
        self._offsets: dict[int, Tensor] = {}
        if expected_encoder_id is not None:
            self.check_encoder(expected_encoder_id, expected_by)

    def check_encoder(self, encoder_id: str, expected_by: str = "the caller") -> None:
        """Raise :class:`TextStoreMismatchError` unless the store was made by ``encoder_id``."""
        if encoder_id != self.encoder_id:
            raise TextStoreMismatchError(
                f"text store {self.path} holds features of encoder {self.encoder_id!r}, but {expected_by} "
                f"expects encoder {encoder_id!r}; use a store made with that encoder "
                "(`semoco-motion text cache`, its encoder option)"
            )

    def __len__(self) -> int:
        return len(self._rows)

    def __contains__(self, caption: object) -> bool:
        return isinstance(caption, str) and caption_key(caption) in self._rows

    def keys(self) -> set[str]:
        return set(self._rows)

    # Handles are per process: a DataLoader worker that receives a pickled store reopens its own.
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_handles"] = {}
        return state

    def _chunk(self, ci: int):
        handle = self._handles.get(ci)
        if handle is None:
            handle = safe_open(str(self.path / self._chunks[ci]), framework="pt", device="cpu")
            self._handles[ci] = handle
            self._offsets[ci] = handle.get_tensor("offsets")
        return handle

    def _locate(self, caption: str) -> tuple[int, int]:
        loc = self._rows.get(caption_key(caption))
        if loc is None:
            raise MotionInputError(
                f"caption {caption!r} is not in text store {self.path}; run "
                "`semoco-motion text cache` on the corpus that holds it"
            )
        return loc

    def get(self, caption: str) -> Tensor:
        """Token features ``[L, C]`` float16 of one caption (valid tokens only)."""
        ci, row = self._locate(caption)
        handle = self._chunk(ci)
        offsets = self._offsets[ci]
        return handle.get_slice("features")[int(offsets[row]) : int(offsets[row + 1])]

    def pooled(self, captions: list[str]) -> Tensor:
        """Masked-mean token features ``[B, C]`` float32 of ``captions``."""
        out = torch.empty(len(captions), self.width)
        for i, caption in enumerate(captions):
            ci, row = self._locate(caption)
            out[i] = self._chunk(ci).get_slice("pooled")[row : row + 1][0].float()
        return out

    def batch(self, captions: list[str]) -> tuple[Tensor, Tensor]:
        """Padded features ``[B, L, C]`` float32 (zero past each caption) and mask ``[B, L]`` bool."""
        rows = [self.get(c) for c in captions]
        length = max((r.shape[0] for r in rows), default=0)
        feats = torch.zeros(len(rows), length, self.width)
        mask = torch.zeros(len(rows), length, dtype=torch.bool)
        for i, r in enumerate(rows):
            feats[i, : r.shape[0]] = r.float()
            mask[i, : r.shape[0]] = True
        return feats, mask


def _empty_index(encoder: TextEncoder) -> dict:
    return {
        "format": STORE_FORMAT,
        "encoder_id": encoder.encoder_id,
        "width": encoder.width,
        "max_tokens": encoder.max_tokens,
        "dtype": "float16",
        "chunks": [],
    }


def build_text_store(
    captions: Iterable[str],
    encoder: TextEncoder,
    out_dir: str | Path,
    batch_size: int = 64,
    chunk_size: int = 4096,
    log: Callable[[str], None] | None = None,
) -> TextFeatureStore:
    """Encode every caption not yet in the store at ``out_dir`` and append it.

    Duplicates (exact text) are encoded once. An existing store made by
    another encoder is refused with :class:`TextStoreMismatchError`.
    """
    out_dir = Path(out_dir)
    index_path = out_dir / INDEX_NAME
    if index_path.exists():
        existing = TextFeatureStore(out_dir, encoder.encoder_id, expected_by=f"text cache with {encoder!r}")
        known = existing.keys()
        index = json.loads(index_path.read_text())
    else:
        known, index = set(), _empty_index(encoder)
    todo: dict[str, str] = {}
    for caption in captions:
        caption = str(caption)
        key = caption_key(caption)
        if key not in known and key not in todo:
            todo[key] = caption
    if log:
        log(f"{len(todo)} new captions to encode with {encoder.encoder_id} ({len(known)} already stored)")
    from semoco_motion.train.progress import progress  # imports Lightning: only when encoding

    items = list(todo.items())
    # a bar on a terminal, a line every 30 s elsewhere; only for callers that asked for notes (the CLI)
    bar = progress(len(items), "text cache", "caption", enabled=log is not None and bool(items))
    for start in range(0, len(items), chunk_size):
        part = items[start : start + chunk_size]
        feats, mask = encoder.encode([c for _, c in part], batch_size=batch_size, progress=bar)
        lengths = mask.sum(1)
        if not torch.isfinite(feats).all():
            raise MotionInputError(f"{encoder.encoder_id}: non-finite token features")
        pooled = feats.sum(1) / lengths[:, None].clamp_min(1)
        offsets = torch.zeros(len(part) + 1, dtype=torch.int64)
        offsets[1:] = lengths.cumsum(0)
        name = f"chunk-{len(index['chunks']):05d}.safetensors"
        tensors = {
            # fp16 has range +-65504; clamping keeps a rare outlier finite instead of inf.
            "features": feats[mask].clamp(-_FP16_MAX, _FP16_MAX).half().contiguous(),
            "offsets": offsets,
            "pooled": pooled.float().contiguous(),
        }
        with atomic_path(out_dir / name, suffix=".safetensors") as tmp:
            save_file(tensors, str(tmp), metadata={"encoder_id": encoder.encoder_id})
        index["chunks"].append({"file": name, "keys": [k for k, _ in part]})
        # The index is rewritten after each chunk, so an interrupted run keeps what it finished.
        atomic_write_text(index_path, json.dumps(index))
        if log:
            log(f"{name}: {len(part)} captions, {int(lengths.sum())} tokens")
    bar.close()
    if not index_path.exists():
        atomic_write_text(index_path, json.dumps(index))
    return TextFeatureStore(out_dir, encoder.encoder_id)
