"""Lightning training of the retrieval model (paper sup:tmr-soma, "Optimization and freezing")."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from torch import Tensor

from semoco_motion.errors import MotionInputError
from semoco_motion.metrics.retrieval import DEFAULT_KS, gallery_retrieval
from semoco_motion.retrieval.losses import LossConfig, near_duplicates, tmr_loss
from semoco_motion.retrieval.model import RetrievalConfig, RetrievalModel
from semoco_motion.train.loop import writes_step_logs
from semoco_motion.train.schedule import check_adamw_settings, warmup_cosine


@dataclass
class OptimConfig:
    """AdamW with linear warm-up and cosine decay (paper: lr 1e-4, no weight decay,
    1,000 warm-up steps, cosine over the run)."""

    lr: float = 1e-4
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.999)
    warmup_steps: int = 1000
    #: Total steps of the cosine; by default the trainer's ``max_steps``.
    total_steps: int | None = None
    #: Floor of the cosine as a fraction of ``lr``.
    min_lr_ratio: float = 0.0

    @classmethod
    def from_dict(cls, data: dict) -> OptimConfig:
        known = {f.name for f in fields(cls)}
        if set(data) - known:
            raise MotionInputError(
                f"unknown optim settings {sorted(set(data) - known)}; known: {sorted(known)}"
            )
        data = dict(data)
        if "betas" in data:
            try:
                data["betas"] = tuple(float(b) for b in data["betas"])
            except (TypeError, ValueError):
                pass  # not numbers: check_adamw_settings names the value
        config = cls(**data)
        check_adamw_settings(config.lr, config.betas, config.weight_decay, section="optim")
        return config


class RetrievalModule(L.LightningModule):
    """Trains a :class:`RetrievalModel` with the TMR-SOMA objective.

    Args:
        model: :class:`RetrievalConfig` fields (``text_width`` and
            ``text_encoder_id`` must match the text store).
        loss: :class:`LossConfig` fields.
        optim: :class:`OptimConfig` fields.
        init_from: an exported retrieval model to start from; tensors whose
            names and shapes match are copied (a text projection of another
            width stays freshly initialised, as in the paper's adaptation).
        freeze_decoder: keep the motion decoder fixed (the paper's adaptation
            of a pretrained model; pointless when training from scratch).
        val_gallery: gallery size of the validation retrieval metrics.
        seed: the run's seed, recorded so that an exported evaluator can be told
            apart from the teacher (a separately trained copy, its own seed).
    """

    def __init__(
        self,
        model: dict,
        loss: dict | None = None,
        optim: dict | None = None,
        init_from: str | None = None,
        freeze_decoder: bool = False,
        val_gallery: int = 32,
        seed: int | None = None,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.model = RetrievalModel(RetrievalConfig.from_dict(model))
        self.loss_cfg = LossConfig.from_dict(loss or {})
        self.optim_cfg = OptimConfig.from_dict(optim or {})
        self.val_gallery = val_gallery
        if init_from:
            self._init_from(Path(init_from))
        if freeze_decoder:
            self.model.motion_decoder.requires_grad_(False)
        self._val: list[tuple[Tensor, Tensor, Tensor]] = []

    def _init_from(self, directory: Path) -> None:
        source = RetrievalModel.from_pretrained(directory).state_dict()
        own = self.model.state_dict()
        # The feature statistics come along: the paper normalises with the pretrained
        # model's statistics (sup:tmr-soma), and setup() leaves installed statistics alone.
        copied = {k: v for k, v in source.items() if k in own and own[k].shape == v.shape}
        own.update(copied)
        self.model.load_state_dict(own)
        skipped = sorted(set(own) - set(copied))
        if skipped:
            print(f"init_from {directory}: {len(copied)} tensors copied, kept fresh: {skipped}")

    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if dm is None:
            return
        dm.store.check_encoder(self.model.config.text_encoder_id, "the retrieval model")
        # Checkpoint restore happens after setup, so a resumed run keeps its saved statistics.
        if not self.model.has_feature_stats and dm.stats is not None:
            self.model.set_feature_stats(dm.stats.mean, dm.stats.std, dm.stats.count)

    def _encode(self, batch: dict) -> tuple[Tensor, tuple[Tensor, Tensor], tuple[Tensor, Tensor]]:
        mask = batch["motion_mask"]
        motion = self.model.normalize_features(batch["motion"]) * mask[..., None]
        motion_dist = self.model.encode_motion(motion, mask)
        text_dist = self.model.encode_text(batch["text"], batch["text_mask"])
        return motion, motion_dist, text_dist

    def _same_text(self, batch: dict) -> Tensor:
        same = near_duplicates(batch["pooled"], batch["caption"], self.loss_cfg.duplicate_cosine)
        keys = batch["key"]
        same_clip = torch.tensor([[a == b for b in keys] for a in keys], device=same.device)
        return same | same_clip

    def _loss(self, batch: dict, sample: bool) -> tuple[Tensor, Any, Any, Any]:
        """``(motion features, motion posterior, text posterior, loss output)`` of a batch."""
        motion, motion_dist, text_dist = self._encode(batch)
        out = tmr_loss(
            self.loss_cfg,
            self.model.decode,
            motion,
            batch["motion_mask"],
            text_dist,
            motion_dist,
            self.model.logit_scale,
            self._same_text(batch),
            sample=sample,
        )
        return motion, motion_dist, text_dist, out

    def training_step(self, batch: dict, batch_idx: int) -> Tensor:
        motion, _, _, out = self._loss(batch, sample=True)
        bs = motion.shape[0]
        self.log("train/loss", out.total, prog_bar=True, batch_size=bs)
        # the breakdown only on steps the loggers write (no Trainer: a bare step, nothing is written)
        if writes_step_logs(self._trainer):
            for name, value in out.terms.items():
                self.log(f"train/{name}", value, batch_size=bs)
            self.log("train/temperature", 1.0 / self.model.logit_scale.exp(), batch_size=bs)
        return out.total

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        motion, motion_dist, text_dist, out = self._loss(batch, sample=False)
        bs = motion.shape[0]
        self.log("val/loss", out.total, prog_bar=True, batch_size=bs, sync_dist=True)
        self.log("val/recon", out.terms["recon"], batch_size=bs, sync_dist=True)
        self._val.append((F.normalize(text_dist[0], dim=-1), F.normalize(motion_dist[0], dim=-1)))

    def on_validation_epoch_end(self) -> None:
        if not self._val:
            return
        t, m = (torch.cat(x) for x in zip(*self._val, strict=True))
        self._val.clear()
        if self.trainer.world_size > 1:
            t, m = (self.all_gather(x).flatten(0, 1) for x in (t, m))
        size = min(self.val_gallery, len(t))
        res = gallery_retrieval(t.float().cpu(), m.float().cpu(), gallery_size=size, repeats=10, full=False)
        rsum = sum(res[f"{d}_g{size}_R@{k}"].mean for d in ("t2m", "m2t") for k in DEFAULT_KS)
        # Every rank computed the same numbers from the gathered embeddings; the sync is a no-op mean.
        self.log("val/t2m_R@1", res[f"t2m_g{size}_R@1"].mean, sync_dist=True)
        self.log("val/m2t_R@1", res[f"m2t_g{size}_R@1"].mean, sync_dist=True)
        self.log("val/t2m_R@5", res[f"t2m_g{size}_R@5"].mean, sync_dist=True)
        self.log("val/rsum", rsum, prog_bar=True, sync_dist=True)

    def configure_optimizers(self):
        cfg = self.optim_cfg
        params = [p for p in self.model.parameters() if p.requires_grad]
        opt = torch.optim.AdamW(params, lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay)
        total = cfg.total_steps or (self.trainer.max_steps if self.trainer.max_steps > 0 else 100_000)
        # A short run (a smoke test of a paper config) still reaches the full learning rate.
        warmup = max(1, min(cfg.warmup_steps, total // 2))
        sched = torch.optim.lr_scheduler.LambdaLR(
            opt, lambda step: warmup_cosine(step, warmup, total, cfg.min_lr_ratio)
        )
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
