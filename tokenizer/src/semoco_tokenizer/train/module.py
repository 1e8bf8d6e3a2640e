"""Lightning training of the SeMoCo codec (paper Sec. 3.2 and appendix "SeMoCo Architecture and Training Details").

One training step on a batch of 64-record windows:

    codec(records, mask)                 encode, quantize (EMA codebook update), decode
    teacher(joints of frames 1..64)      frozen 256-D window descriptors, no_grad (when L_sem is on)
    L = L_pos + 0.5 L_vel + 0.25 L_acc + 0.5 L_skate + 0.02 L_VQ + 0.15 L_sem

Optimiser (appendix): AdamW, weight decay 1e-4, betas (0.9, 0.95), 500
linear warm-up steps then cosine decay, gradient clipping 1.0 (a Trainer
setting), bf16, seed 3407. The paper gives neither a learning rate nor a
step count; the configs use 2e-4 and 100k steps (a deviation, see
``configs/semoco.yaml``).

The teacher is held outside the module's ``nn.Module`` tree: it is not in
the state dict, not in the optimiser and never trained; it is loaded from
``teacher_dir`` at ``setup`` only when the semantic loss is on.

DDP: Lightning calls :meth:`training_step` from inside the
DistributedDataParallel wrapper's forward, so the codec call below runs in
the wrapped forward and its gradients are all-reduced (reference.md,
"Pitfalls": never reach past the wrapper to an inner module in the step).
The codebooks all-reduce their EMA statistics themselves and broadcast
rank 0's random draws, so every rank's codebooks stay equal without DDP's
buffer broadcast, which :meth:`setup` turns off: that broadcast is a
collective in every forward, validation's included, and the ranks hold
different numbers of validation batches (one validation shard: rank 1 has
none), so the first validation would hang.

Exact resume: parameters, codebook buffers (EMA counts, sums, initialised
flags), optimiser and schedule are in the Lightning checkpoint; this module
adds the random-number state of every rank (dropout, quantizer dropout and
dead-code replacement draw from it), restored at the first training batch
after the restore, and the data module adds the data position.
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
from lightning.pytorch.strategies import DDPStrategy
from torch import Tensor

from semoco_motion.distributed import gather_objects
from semoco_motion.errors import MotionInputError
from semoco_motion.retrieval.roles import load_teacher
from semoco_motion.skeleton import SMPL22_IN_SOMA77
from semoco_motion.stats import NormStats
from semoco_motion.train.loop import writes_step_logs
from semoco_motion.train.resume import rng_state, set_rng_state, this_rank_rng
from semoco_motion.train.schedule import adamw_warmup_cosine
from semoco_tokenizer.models import CodecConfig, CodecOutput, SeMoCo, semantic_loss
from semoco_tokenizer.models.columns import packet_codebooks
from semoco_tokenizer.train.data import target_joints, teacher_inputs
from semoco_tokenizer.train.losses import LOSS_TERMS, CodecLoss

#: Version of the ``checkpoint["semoco"]`` entry.
CHECKPOINT_FORMAT = "semoco-codec-checkpoint/1"
PRESETS = ("paper", "tiny")


def build_codec_config(preset: str = "paper", codec: dict[str, Any] | None = None) -> CodecConfig:
    """A preset (``paper`` or ``tiny``) with field overrides.

    Args:
        preset: :meth:`CodecConfig.paper` or :meth:`CodecConfig.tiny`.
        codec: :class:`CodecConfig` fields to override (JSON form: lists for tuples);
            ``loss`` may name only some weights, the others keep the preset's.

    Raises:
        ValueError: unknown preset or field, or an invalid combination.
    """
    if preset not in PRESETS:
        raise ValueError(f"preset {preset!r}: expected one of {PRESETS}")
    base = (CodecConfig.paper() if preset == "paper" else CodecConfig.tiny()).to_dict()
    overrides = dict(codec or {})
    if isinstance(overrides.get("loss"), dict):
        overrides["loss"] = {**base["loss"], **overrides["loss"]}
    return CodecConfig.from_dict({**base, **overrides})


class SeMoCoModule(L.LightningModule):
    """The codec, its loss and its optimiser.

    Args:
        preset: ``paper`` or ``tiny`` (:func:`build_codec_config`).
        codec: :class:`CodecConfig` overrides, e.g. ``{quantizer: single_chain,
            semantic_loss: false}`` for an ablation variant.
        teacher_dir: exported retrieval model whose ``window_descriptor`` gives the
            semantic targets; required when the config's ``semantic_loss`` is on.
        lr: peak learning rate (not given by the paper; 2e-4 by default).
        weight_decay, betas: AdamW settings (paper: 1e-4, (0.9, 0.95)).
        warmup_steps: linear warm-up steps (paper: 500).
        min_lr_ratio: final learning rate of the cosine, as a fraction of ``lr``.
        codebook_log_every_n_steps: how often the per-level usage is logged (on the steps the
            logger writes that are also a multiple of this, counted from 1).
    """

    def __init__(
        self,
        preset: str = "paper",
        codec: dict[str, Any] | None = None,
        teacher_dir: str | None = None,
        lr: float = 2e-4,
        weight_decay: float = 1e-4,
        betas: tuple[float, float] = (0.9, 0.95),
        warmup_steps: int = 500,
        min_lr_ratio: float = 0.0,
        codebook_log_every_n_steps: int = 10,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.config = build_codec_config(preset, codec)
        self.codec = SeMoCo(self.config)
        self.teacher_dir = teacher_dir
        self.lr, self.weight_decay, self.betas = lr, weight_decay, tuple(betas)
        self.warmup_steps, self.min_lr_ratio = warmup_steps, min_lr_ratio
        self.codebook_log_every_n_steps = max(1, codebook_log_every_n_steps)
        self.stats: NormStats | None = None
        self.loss_fn: CodecLoss | None = None
        self.corpus: dict[str, Any] = {}
        # a list keeps the frozen teacher out of the module tree (state dict, optimiser, .train())
        self._teacher: list[Any] = []
        self._pending_rng: dict[str, Any] | None = None
        self._val: dict[str, Tensor] = {}

    # --- set-up --------------------------------------------------------------------

    @property
    def needs_teacher(self) -> bool:
        """Whether the config's semantic loss needs teacher descriptors."""
        return self.config.semantic_loss

    @property
    def teacher(self) -> Any | None:
        """The frozen teacher (a ``RetrievalModel``), or None."""
        return self._teacher[0] if self._teacher else None

    def set_stats(self, stats: NormStats) -> None:
        """Install the normalisation statistics of the training corpus (builds the loss)."""
        self.stats = stats
        self.loss_fn = CodecLoss.from_config(self.config, stats).to(self.device)

    def load_teacher(self) -> None:
        """Load and check the teacher (idempotent)."""
        if self.teacher is not None:
            return
        if self.teacher_dir is None:
            raise MotionInputError(
                "the codec config has semantic_loss on, which needs the frozen teacher: set "
                "model.teacher_dir (an exported retrieval model), or model.codec.semantic_loss: false"
            )
        teacher = load_teacher(self.teacher_dir, self.device)
        width = int(teacher.config.latent_dim)
        if width != self.config.semantic_dim:
            raise MotionInputError(
                f"teacher {self.teacher_dir} gives {width}-D descriptors but the codec's semantic head "
                f"outputs {self.config.semantic_dim}: set model.codec.semantic_dim to {width}"
            )
        self._teacher = [teacher]

    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if dm is not None and hasattr(dm, "stats"):
            self.set_stats(dm.stats)
            self.corpus = {"dir": str(dm.corpus_dir), "manifest_sha256": dm.corpus_manifest_sha256}
            if self.needs_teacher and dm.with_joints is None:
                dm.with_joints = True
        if self.needs_teacher and stage in ("fit", "validate"):
            self.load_teacher()
        strategy = self.trainer.strategy if self._trainer is not None else None
        if isinstance(strategy, DDPStrategy):
            # read by the strategy when it wraps the module, after this hook (see the module docstring)
            strategy._ddp_kwargs["broadcast_buffers"] = False

    def on_fit_start(self) -> None:
        if self.trainer.world_size > 1:
            # seed_everything gives every rank the same seed, hence the same dropout and quantizer-
            # dropout draws on every rank; offset by the rank (codebook draws are broadcast from
            # rank 0 anyway). A resumed run replaces this state with the checkpoint's.
            torch.manual_seed(torch.initial_seed() + self.global_rank)

    # --- steps -----------------------------------------------------------------------

    def forward(self, records: Tensor, mask: Tensor | None = None) -> CodecOutput:
        """The codec's forward: ``records [B, T, 499]``, ``mask [B, T]`` -> ``CodecOutput``."""
        return self.codec(records, mask)

    def _teacher_descriptors(self, batch: dict[str, Any]) -> tuple[Tensor, Tensor]:
        teacher = self.teacher
        assert teacher is not None
        if teacher.device != self.device:
            teacher.to(self.device)
        joints, weight = teacher_inputs(batch)
        with torch.no_grad(), torch.autocast(device_type=self.device.type, enabled=False):
            # the stop-gradient target of eq. (semantic-alignment), in float32 even under bf16
            target = teacher.window_descriptor(joints.float())
        return target, weight

    def _losses(self, batch: dict[str, Any]) -> tuple[dict[str, Tensor], CodecOutput]:
        if self.loss_fn is None:
            raise RuntimeError("no normalisation statistics: train through CodecDataModule or call set_stats")
        records, mask = batch["records"], batch["mask"]
        out = self(records, mask)  # through forward, i.e. inside the strategy's wrapped call
        sem = None
        if self.needs_teacher:
            target, weight = self._teacher_descriptors(batch)
            sem = semantic_loss(out.semantic_descriptor, target, weight)
        terms = self.loss_fn(out.reconstruction, records, mask, out.commitment, sem, target_joints(batch))
        return terms, out

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> Tensor:
        terms, out = self._losses(batch)
        b = batch["records"].shape[0]
        self.log("train/loss", terms["total"], prog_bar=True, batch_size=b)
        if writes_step_logs(self.trainer):
            self.log_dict({f"train/{k}": v for k, v in terms.items() if k != "total"}, batch_size=b)
            # on a written step, so a row's codebook figures are its own step's (not up to
            # log_every_n_steps - 1 steps older)
            if (self.global_step + 1) % self.codebook_log_every_n_steps == 0:
                self.log_dict(self._codebook_metrics(out), batch_size=b)
        return terms["total"]

    @torch.no_grad()
    def _codebook_metrics(self, out: Any) -> dict[str, Tensor]:
        """Per packet column: batch usage, perplexity, dead-code ratio, residual error."""
        metrics: dict[str, Tensor] = {}
        pmask = out.packet_mask
        codes = out.codes if pmask is None else out.codes[pmask]
        codes = codes.reshape(-1, codes.shape[-1])
        for column, book in enumerate(packet_codebooks(self.codec)):
            name = f"c{column:02d}"
            used = torch.bincount(codes[:, column], minlength=book.size) > 0
            metrics[f"train/usage/{name}"] = used.float().mean()
            replaced = out.metrics.get(f"dead_codes/{name}")
            if replaced is not None:
                metrics[f"train/dead_ratio/{name}"] = replaced.float() / book.size
            for key in ("perplexity", "residual_mse"):
                value = out.metrics.get(f"{key}/{name}")
                if value is not None:
                    metrics[f"train/{key}/{name}"] = value.float()
        if "active_levels" in out.metrics:
            metrics["train/active_levels"] = out.metrics["active_levels"].float()
        return metrics

    def on_validation_epoch_start(self) -> None:
        self._val = {}

    def _accumulate(self, name: str, total: Tensor, count: float | Tensor) -> None:
        value = torch.stack([total.detach().double(), torch.as_tensor(count, dtype=torch.float64)])
        value = value.to(self.device)
        self._val[name] = self._val[name] + value if name in self._val else value

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        terms, out = self._losses(batch)
        b = float(batch["records"].shape[0])
        for k, v in terms.items():
            self._accumulate(k, v * b, b)
        assert self.loss_fn is not None
        with torch.no_grad():
            pred = self.loss_fn.joints(out.reconstruction)
            tgt = target_joints(batch)
            tgt = self.loss_fn.joints(batch["records"]) if tgt is None else tgt.to(pred)
            # pelvis-aligned per-joint error (mm) on real frames, as in the evaluation protocol
            err = ((pred - pred[..., :1, :]) - (tgt - tgt[..., :1, :])).norm(dim=-1) * 1000.0
            frames = batch["mask"].to(err.dtype)[..., None]
            self._accumulate("mpjpe77_mm", (err * frames).sum(), frames.sum() * err.shape[-1])
            sub = err[..., list(SMPL22_IN_SOMA77)]
            self._accumulate("mpjpe22_mm", (sub * frames).sum(), frames.sum() * sub.shape[-1])

    def _val_names(self) -> list[str]:
        """Accumulated validation quantities: the same list on every rank, whatever its batches were."""
        terms = [t for t in LOSS_TERMS if t != "semantic" or self.needs_teacher]
        return ["total", *terms, "mpjpe77_mm", "mpjpe22_mm"]

    def on_validation_epoch_end(self) -> None:
        names = self._val_names()
        zero = torch.zeros(2, dtype=torch.float64, device=self.device)
        # one collective for every term, on every rank: ranks may have run different numbers of
        # batches (shards differ in size), some none at all
        local = torch.stack([self._val.get(n, zero) for n in names])
        stacked = self.trainer.strategy.reduce(local, reduce_op="sum")
        if float(stacked[0, 1]) == 0:
            self._val = {}
            return
        values = {n: stacked[i, 0] / stacked[i, 1].clamp_min(1.0) for i, n in enumerate(names)}
        logged = {"val_loss": values.pop("total")}
        logged["val_mpjpe77_mm"] = values.pop("mpjpe77_mm")
        logged["val_mpjpe22_mm"] = values.pop("mpjpe22_mm")
        logged.update({f"val/{k}": v for k, v in values.items()})
        # already global; sync_dist only tells Lightning so (a mean of equal values)
        self.log_dict({k: v.float() for k, v in logged.items()}, sync_dist=True)
        self._val = {}

    # --- optimiser -----------------------------------------------------------------------

    def configure_optimizers(self) -> dict[str, Any]:
        return adamw_warmup_cosine(
            self.codec.parameters(), self.lr, self.betas, self.weight_decay, self.warmup_steps,
            self.min_lr_ratio, self.trainer.max_steps,
        )  # fmt: skip

    # --- checkpoints ------------------------------------------------------------------------

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        rng = gather_objects(rng_state())  # collective under DDP: every rank saves
        teacher = self.teacher
        checkpoint["semoco"] = {
            "format": CHECKPOINT_FORMAT,
            "codec_config": self.config.to_dict(),
            "stats": None
            if self.stats is None
            else {
                "mean": torch.as_tensor(self.stats.mean),
                "std": torch.as_tensor(self.stats.std),
                "count": int(self.stats.count),
            },
            "teacher": None
            if not self.needs_teacher
            else {"dir": self.teacher_dir, "id": getattr(teacher, "model_id", None)},
            "corpus": dict(self.corpus),
            "rng": rng,
        }

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        entry = checkpoint.get("semoco") or {}
        stats = entry.get("stats")
        if stats is not None and self.stats is None:
            self.set_stats(NormStats(stats["mean"].numpy(), stats["std"].numpy(), int(stats["count"])))
        if entry.get("corpus") and not self.corpus:
            self.corpus = dict(entry["corpus"])
        # restored at the first training batch: Lightning draws from the generator in between
        # (DataLoader worker seeds), which the uninterrupted run did before step 0
        self._pending_rng = this_rank_rng(entry.get("rng"))

    def on_train_batch_start(self, batch: Any, batch_idx: int) -> None:
        if self._pending_rng is not None:
            set_rng_state(self._pending_rng)
            self._pending_rng = None
