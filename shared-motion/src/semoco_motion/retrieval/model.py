"""TMR-style retrieval model: variational motion and text encoders, a motion decoder.

Paper sup:tmr-soma (after TMR, Petrovich et al. 2023): two ACTOR-style
variational Transformer encoders map 186-D motion features and token-level
text features to a diagonal Gaussian in a shared latent space; a Transformer
decoder maps a latent back to the feature sequence. Retrieval uses
L2-normalised latents. The same class serves two frozen roles:

* teacher: :meth:`RetrievalModel.window_descriptor`, a unit 256-D descriptor
  of a 64-frame 50 fps window that the SeMoCo semantic head distils into;
* evaluator: :meth:`RetrievalModel.embed_motion` / :meth:`RetrievalModel.embed_text`,
  a copy trained in its own run, identified by :attr:`RetrievalModel.model_id`.

Exported models are a directory with ``model.safetensors`` (weights and the
feature normalisation statistics, no pickle) and ``config.json``;
:meth:`RetrievalModel.from_pretrained` needs neither Lightning nor the
training code.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from torch import Tensor, nn

from semoco_motion.atomic import atomic_path, atomic_write_text, read_json
from semoco_motion.canonical import CORPUS_FPS
from semoco_motion.errors import MotionInputError
from semoco_motion.exports import file_sha256
from semoco_motion.retrieval.features import (
    CONTACT_SLICE,
    FEATURE_DIM,
    FEATURE_FPS,
    FEATURE_SLICES,
    joints_to_features,
)
from semoco_motion.skeleton import EVALUATOR30

MODEL_FORMAT = "semoco-retrieval/1"
WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.json"


@dataclass
class RetrievalConfig:
    """Architecture of a :class:`RetrievalModel` (defaults: the paper's, sup:tmr-soma).

    Attributes:
        text_width: width C of the token features the text encoder reads.
        text_encoder_id: the text encoder those features come from; stores and
            callers with another id are refused.
        latent_dim: width of the Transformers and of the latent (256).
        num_layers: encoder layers, each modality (6).
        decoder_layers: motion decoder layers (6).
        num_heads: attention heads (4).
        ff_dim: feed-forward width (1,024).
        dropout: dropout in the Transformers (0.1).
        attention_dropout: dropout on the attention weights; None = ``dropout`` (TMR's
            layers). 0 lets the CPU use the fused attention kernel: with attention
            dropout PyTorch falls back to the unfused one, about 6x slower at 300 frames.
        temperature_init: initial InfoNCE temperature; the logit scale is learned (0.1).
        max_frames: longest 30 fps feature sequence seen in training (training
            crops); evaluation embeds clips up to this length.
    """

    text_width: int = 384
    text_encoder_id: str = ""
    latent_dim: int = 256
    num_layers: int = 6
    decoder_layers: int = 6
    num_heads: int = 4
    ff_dim: int = 1024
    dropout: float = 0.1
    attention_dropout: float | None = None
    temperature_init: float = 0.1
    max_frames: int = 300

    @classmethod
    def from_dict(cls, data: dict) -> RetrievalConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise MotionInputError(f"unknown retrieval model settings {unknown}; known: {sorted(known)}")
        return cls(**data)


def sinusoidal_positions(length: int, width: int, device: torch.device | None = None) -> Tensor:
    """Fixed sinusoidal position codes ``[length, width]`` (any length: no table to outgrow)."""
    pos = torch.arange(length, dtype=torch.float32, device=device)[:, None]
    freq = torch.exp(torch.arange(0, width, 2, dtype=torch.float32, device=device) * (-math.log(1e4) / width))
    pe = torch.zeros(length, width, device=device)
    pe[:, 0::2] = torch.sin(pos * freq)
    pe[:, 1::2] = torch.cos(pos * freq[: width // 2])
    return pe


def _set_attention_dropout(layer: nn.Module, cfg: RetrievalConfig) -> None:
    """Give every attention of a Transformer layer ``cfg.attention_dropout`` (before the layer is cloned)."""
    if cfg.attention_dropout is None:
        return
    for module in layer.modules():
        if isinstance(module, nn.MultiheadAttention):
            module.dropout = float(cfg.attention_dropout)


#: a padded motion batch runs through the motion encoder and decoder in this many runs of rows of
#: similar length (:func:`length_groups`)
LENGTH_GROUPS = 4


def length_groups(mask: Tensor, groups: int = LENGTH_GROUPS) -> list[tuple[Tensor, int]]:
    """A padded batch's rows, sorted by length, in ``groups`` runs: ``[(row indices, frames)]``.

    ``frames`` is the run's last valid frame + 1 (at least 1), so ``x[rows, :frames]`` drops
    only padding. Masked frames change no valid output of the encoder or decoder, so running
    each run cut to its own length gives the same outputs as the whole padded batch, for less:
    attention costs the square of the padded length (demo clips of 2.5 - 10 s, batches padded
    to the longest, paid for about twice their frames).
    """
    t = mask.shape[1]
    frames = (mask * torch.arange(1, t + 1, device=mask.device)).amax(dim=1).clamp_min(1)
    if int(frames.min()) == t:  # nothing padded (the teacher's fixed windows): one run
        return [(torch.arange(len(frames), device=mask.device), t)]
    order = frames.argsort(stable=True)
    return [(rows, int(frames[rows].max())) for rows in order.chunk(max(1, min(groups, len(order))))]


def _restore_order(parts: list[Tensor], groups: list[tuple[Tensor, int]]) -> Tensor:
    """Rows computed run by run (``parts``, in :func:`length_groups` order) back in batch order."""
    inverse = torch.cat([rows for rows, _ in groups]).argsort()
    return torch.cat(parts)[inverse]


class ActorEncoder(nn.Module):
    """Sequence ``[B, T, in_dim]`` + mask -> Gaussian ``(mu, logvar)``, each ``[B, latent]``.

    ACTOR-style: two learned query tokens (one reads out the mean, one the log
    variance) are prepended to the projected sequence, and a Transformer
    encoder (post-norm, GELU, as TMR) attends over tokens and valid frames.
    """

    def __init__(self, in_dim: int, cfg: RetrievalConfig) -> None:
        super().__init__()
        d = cfg.latent_dim
        self.proj = nn.Linear(in_dim, d)
        self.dist_tokens = nn.Parameter(torch.randn(2, d) * 0.02)
        self.dropout = nn.Dropout(cfg.dropout)
        layer = nn.TransformerEncoderLayer(
            d, cfg.num_heads, cfg.ff_dim, cfg.dropout, activation="gelu", batch_first=True
        )
        _set_attention_dropout(layer, cfg)
        self.layers = nn.TransformerEncoder(layer, cfg.num_layers, enable_nested_tensor=False)

    def forward(self, x: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
        b, t, _ = x.shape
        h = torch.cat([self.dist_tokens.expand(b, -1, -1), self.proj(x)], dim=1)
        h = self.dropout(h + sinusoidal_positions(t + 2, h.shape[-1], h.device))
        valid = torch.cat([torch.ones(b, 2, dtype=torch.bool, device=x.device), mask], dim=1)
        out = self.layers(h, src_key_padding_mask=~valid)
        return out[:, 0], out[:, 1]


class MotionDecoder(nn.Module):
    """Latent ``[B, latent]`` + frame mask ``[B, T]`` -> features ``[B, T, 186]``.

    ACTOR-style: position codes of the T frames are the queries, the latent is
    the only memory token.
    """

    def __init__(self, cfg: RetrievalConfig, out_dim: int = FEATURE_DIM) -> None:
        super().__init__()
        d = cfg.latent_dim
        layer = nn.TransformerDecoderLayer(
            d, cfg.num_heads, cfg.ff_dim, cfg.dropout, activation="gelu", batch_first=True
        )
        _set_attention_dropout(layer, cfg)
        self.layers = nn.TransformerDecoder(layer, cfg.decoder_layers)
        self.out = nn.Linear(d, out_dim)

    def forward(self, z: Tensor, mask: Tensor) -> Tensor:
        b, t = mask.shape
        queries = sinusoidal_positions(t, z.shape[-1], z.device).expand(b, -1, -1)
        if self.training and any(layer.multihead_attn.dropout > 0 for layer in self.layers.layers):
            # dropout on the one cross-attention weight (TMR's layers in training): the general path
            h = self.layers(queries, z[:, None], tgt_key_padding_mask=~mask)
        else:
            h = self._one_token_memory(queries, z, ~mask)
        return self.out(h) * mask[..., None]

    def _one_token_memory(self, h: Tensor, z: Tensor, padding: Tensor) -> Tensor:
        """The decoder layers (post-norm) with the cross-attention read off directly.

        The memory is one token, so every query's softmax over it is 1 and the cross-attention
        gives every frame the same ``out_proj(v_proj(z))``: computed once per row ``[B, D]``
        instead of projecting T queries and attending (about 27% of a decoder step at 300
        frames). The same outputs and the same dropout draws as ``nn.TransformerDecoder``.
        """
        b, t, d = h.shape
        for layer in self.layers.layers:
            attn = layer.self_attn(h, h, h, key_padding_mask=padding, need_weights=False)[0]
            h = layer.norm1(h + layer.dropout1(attn))
            cross = layer.multihead_attn
            value = cross.out_proj(F.linear(z, cross.in_proj_weight[2 * d :], cross.in_proj_bias[2 * d :]))
            # laid out time-major as nn.MultiheadAttention returns it, so dropout draws the same mask
            value = value[None].expand(t, b, d).contiguous().transpose(0, 1)
            h = layer.norm2(h + layer.dropout2(value))
            ff = layer.linear2(layer.dropout(layer.activation(layer.linear1(h))))
            h = layer.norm3(h + layer.dropout3(ff))
        return h


class RetrievalModel(nn.Module):
    """Motion encoder, text encoder, motion decoder, logit scale and feature statistics.

    Inputs of the ``encode_*`` methods are what training sees: normalised
    motion features ``[B, T, 186]`` with a frame mask ``[B, T]``, and token
    features ``[B, L, C]`` with a token mask ``[B, L]`` (True = valid).
    """

    def __init__(self, config: RetrievalConfig) -> None:
        super().__init__()
        self.config = config
        self.motion_encoder = ActorEncoder(FEATURE_DIM, config)
        self.text_encoder = ActorEncoder(config.text_width, config)
        self.motion_decoder = MotionDecoder(config)
        # CLIP-style learned logit scale; paper: initial temperature 0.1.
        self.logit_scale = nn.Parameter(torch.tensor(math.log(1.0 / config.temperature_init)))
        # Feature statistics from the training split travel with the weights.
        self.register_buffer("feature_mean", torch.zeros(FEATURE_DIM))
        self.register_buffer("feature_std", torch.ones(FEATURE_DIM))
        self.register_buffer("feature_count", torch.zeros((), dtype=torch.int64))
        #: ``tmr-`` + 16 hex digits of the SHA-256 of model.safetensors; set on export / load.
        self.model_id: str | None = None

    # --- statistics ----------------------------------------------------------

    def set_feature_stats(self, mean: Tensor | np.ndarray, std: Tensor | np.ndarray, count: int) -> None:
        """Install the training split's feature mean / std ``[186]`` (contacts: 0 / 1)."""
        mean = torch.as_tensor(np.asarray(mean), dtype=torch.float32).clone()
        std = torch.as_tensor(np.asarray(std), dtype=torch.float32).clone()
        if mean.shape != (FEATURE_DIM,) or std.shape != (FEATURE_DIM,) or not (std > 0).all():
            raise MotionInputError(f"feature stats must be [{FEATURE_DIM}] with positive std")
        mean[CONTACT_SLICE], std[CONTACT_SLICE] = 0.0, 1.0
        self.feature_mean.copy_(mean)
        self.feature_std.copy_(std)
        self.feature_count.fill_(int(count))

    @property
    def has_feature_stats(self) -> bool:
        return int(self.feature_count) > 0

    def normalize_features(self, features: Tensor) -> Tensor:
        """Raw features ``[..., 186]`` -> normalised (contact channels untouched)."""
        return (features - self.feature_mean) / self.feature_std

    # --- training-side forward -------------------------------------------------

    def encode_motion(self, features: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
        """Normalised features ``[B, T, 186]``, mask ``[B, T]`` -> ``(mu, logvar)`` ``[B, D]``."""
        groups = length_groups(mask)
        parts = [self.motion_encoder(features[rows, :n], mask[rows, :n]) for rows, n in groups]
        mu = _restore_order([mu for mu, _ in parts], groups)
        logvar = _restore_order([logvar for _, logvar in parts], groups)
        return mu, logvar

    def encode_text(self, features: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
        """Token features ``[B, L, C]``, mask ``[B, L]`` -> ``(mu, logvar)`` ``[B, D]``."""
        if features.shape[-1] != self.config.text_width:
            raise MotionInputError(
                f"text features have width {features.shape[-1]}; this model reads {self.config.text_width} "
                f"({self.config.text_encoder_id})"
            )
        return self.text_encoder(features, mask)

    def decode(self, z: Tensor, mask: Tensor) -> Tensor:
        """Latent ``[B, D]`` -> normalised features ``[B, T, 186]`` (zero where mask is False)."""
        groups = length_groups(mask)
        t = mask.shape[1]
        parts = [F.pad(self.motion_decoder(z[rows], mask[rows, :n]), (0, 0, 0, t - n)) for rows, n in groups]
        return _restore_order(parts, groups)

    # --- frozen roles ------------------------------------------------------------

    @contextlib.contextmanager
    def _inference(self) -> Iterator[None]:
        """Eval mode (no dropout) and no autograd, restoring the previous mode afterwards."""
        was_training = self.training
        self.eval()
        try:
            with torch.no_grad():
                yield
        finally:
            self.train(was_training)

    @property
    def device(self) -> torch.device:
        return self.feature_mean.device

    def freeze(self) -> RetrievalModel:
        """Eval mode and ``requires_grad = False`` everywhere (teacher / evaluator use)."""
        self.eval()
        self.requires_grad_(False)
        return self

    def _pad_features(self, clips: list[Tensor]) -> tuple[Tensor, Tensor]:
        length = max(c.shape[0] for c in clips)
        feats = torch.zeros(len(clips), length, FEATURE_DIM, device=self.device)
        mask = torch.zeros(len(clips), length, dtype=torch.bool, device=self.device)
        for i, c in enumerate(clips):
            feats[i, : c.shape[0]] = c.to(self.device)
            mask[i, : c.shape[0]] = True
        return feats, mask

    def embed_features(self, features: list[Tensor] | Tensor, mask: Tensor | None = None) -> Tensor:
        """Unit motion embeddings ``[B, D]`` of raw 186-D features (list of ``[T_i, 186]`` or padded + mask).

        Deterministic: eval mode, posterior mean, L2-normalised.
        """
        if isinstance(features, list | tuple):
            features, mask = self._pad_features(list(features))
        elif mask is None:
            mask = torch.ones(features.shape[:2], dtype=torch.bool, device=features.device)
        with self._inference():
            x = self.normalize_features(features.to(self.device).float()) * mask.to(self.device)[..., None]
            mu, _ = self.encode_motion(x, mask.to(self.device))
        return F.normalize(mu, dim=-1)

    def embed_motion(
        self,
        joints: Sequence[Tensor | np.ndarray] | Tensor | np.ndarray,
        lengths: Sequence[int] | Tensor | None = None,
        fps: float = CORPUS_FPS,
    ) -> Tensor:
        """Evaluator role: unit motion embeddings ``[B, D]``.

        Args:
            joints: SOMA77 (or 30-joint) positions in metres, y up: a list of
                ``[N_i, J, 3]`` clips, or a padded batch ``[B, N, J, 3]``.
            lengths: valid frames of each padded clip (all ``N`` when omitted).
            fps: frame rate of ``joints`` (the corpus's 50 by default).
        """
        if isinstance(joints, list | tuple):
            clips = [torch.as_tensor(np.asarray(j) if not isinstance(j, Tensor) else j) for j in joints]
        else:
            batch = torch.as_tensor(joints)
            if batch.ndim != 4:
                raise MotionInputError(f"a padded joint batch is [B, N, J, 3], got {tuple(batch.shape)}")
            n = [batch.shape[1]] * batch.shape[0] if lengths is None else [int(v) for v in lengths]
            if len(n) != batch.shape[0]:
                raise MotionInputError(f"{len(n)} lengths for a batch of {batch.shape[0]} clips")
            clips = [batch[i, : n[i]] for i in range(batch.shape[0])]
        if not clips:
            raise MotionInputError("embed_motion of no clips")
        return self.embed_features([joints_to_features(c, fps) for c in clips])

    def embed_text(self, features: Tensor, mask: Tensor) -> Tensor:
        """Evaluator role: unit text embeddings ``[B, D]`` of token features ``[B, L, C]`` + mask ``[B, L]``."""
        with self._inference():
            features = features.to(self.device).float() * mask.to(self.device)[..., None]
            mu, _ = self.encode_text(features, mask.to(self.device).bool())
        return F.normalize(mu, dim=-1)

    def window_descriptor(self, joints: Tensor, fps: float = CORPUS_FPS) -> Tensor:
        """Teacher role: unit descriptors ``[B, D]`` of windows ``[B, 64, 77, 3]`` (metres, 50 fps).

        Frozen and deterministic: eval mode, posterior mean, no gradient
        (the SeMoCo semantic loss treats it as a constant target).
        """
        joints = torch.as_tensor(joints)
        if joints.ndim != 4 or joints.shape[1] < 2:
            raise MotionInputError(
                f"windows are [B, N >= 2, 77, 3] joint positions, got {tuple(joints.shape)}"
            )
        with torch.no_grad():
            feats = joints_to_features(joints.to(self.device), fps)
            return self.embed_features(feats).detach()

    # --- files ----------------------------------------------------------------------

    def save_pretrained(self, directory: str | Path, extra: dict | None = None) -> str:
        """Write ``model.safetensors`` + ``config.json`` into ``directory``; return the model id."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        state = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        with atomic_path(directory / WEIGHTS_NAME, suffix=".safetensors") as tmp:
            save_file(state, str(tmp), metadata={"format": MODEL_FORMAT})
        self.model_id = file_model_id(directory / WEIGHTS_NAME)
        config = {
            "format": MODEL_FORMAT,
            "model_id": self.model_id,
            "config": asdict(self.config),
            "text_encoder_id": self.config.text_encoder_id,
            "features": {
                "fps": FEATURE_FPS,
                "dim": FEATURE_DIM,
                "joints_soma77": list(EVALUATOR30),
                "slices": {k: [s.start, s.stop] for k, s in FEATURE_SLICES.items()},
            },
            "feature_stats": {
                "count": int(self.feature_count),
                "mean": self.feature_mean.tolist(),
                "std": self.feature_std.tolist(),
            },
            **(extra or {}),
        }
        atomic_write_text(directory / CONFIG_NAME, json.dumps(config, indent=1))
        return self.model_id

    @classmethod
    def from_pretrained(cls, directory: str | Path, device: str | torch.device = "cpu") -> RetrievalModel:
        """Load an exported model (frozen, eval mode) from ``directory``."""
        directory = Path(directory)
        meta = read_json(
            directory / CONFIG_NAME,
            missing=f"{directory}: no {CONFIG_NAME}; not an exported retrieval model",
            fmt=MODEL_FORMAT,
        )
        model = cls(RetrievalConfig.from_dict(meta["config"]))
        weights = directory / WEIGHTS_NAME
        if not weights.is_file():
            raise MotionInputError(f"{directory}: no {WEIGHTS_NAME}")
        missing, unexpected = model.load_state_dict(load_file(str(weights)), strict=False)
        if missing or unexpected:
            raise MotionInputError(f"{weights}: missing tensors {missing}, unexpected tensors {unexpected}")
        model.model_id = file_model_id(weights)
        return model.to(device).freeze()


def file_model_id(weights: str | Path) -> str:
    """``tmr-`` + the first 16 hex digits of the SHA-256 of a ``model.safetensors``."""
    return "tmr-" + file_sha256(weights)[:16]
