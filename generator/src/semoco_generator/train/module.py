"""Lightning training of the dual-axis generator (paper, "Dual-axis motion language model", and the
supplementary generator training details; reference.md "Dual-axis generator").

One training step on a batch of packet sequences with caption features::

    drop_text = Bernoulli(null_text_prob) OR (clip has no caption)     classifier-free guidance
    out = DualAxisLM(codes, code_mask, text, text_mask, drop_text)     teacher-forced, both axes
    L = 1.5 CE(q_sem) + lambda_code(step) SUM_i w_i CE(q_kin_i) + 1.0 BCE(EOS)   (losses.py)

Optimiser (paper): AdamW lr 2e-4, weight decay 0.01, betas (0.9, 0.95),
4,000 linear warm-up steps then cosine decay (:func:`semoco_motion.train.schedule.warmup_cosine`),
gradient clipping 1.0 and bf16-mixed precision (Trainer settings in the
YAML configs), seed 3407, batch 32 per process, 100,000 steps.

The embedding tables take their sizes from the packets' ``meta.json``
(``codebook_sizes``) and the text projection its input width from the text
store: the CLI links ``data.codebook_sizes``, ``data.text_dim`` and
``data.max_text_tokens`` into this module, and :meth:`setup` checks them
against the data module it trains on.

Validation: ``val_loss`` is the objective on the val split with every
caption kept (uncaptioned clips use the null text) and at the full
``lambda_code`` (the ramp would make the losses of different steps
incomparable, and the best checkpoint is chosen on it); each term is a mean
over the valid packets of the whole split, across ranks. The test split is
never read.

DDP: Lightning calls :meth:`training_step` inside the DistributedDataParallel
wrapper's forward, and the step calls ``self(...)``, so the model runs in the
wrapped call and its gradients are all-reduced (reference.md, "Pitfalls").

Exact resume: weights, optimiser and schedule are in the Lightning
checkpoint; this module adds every rank's random-number state (the null-text
draws come from it), restored at the first training batch after the restore,
and the data module adds the data position.
"""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
from torch import Tensor

from semoco_generator.models import DualAxisInputs, DualAxisLM, DualAxisOutput, GeneratorConfig
from semoco_generator.train.losses import GeneratorLossWeights, generator_loss
from semoco_motion.distributed import gather_objects
from semoco_motion.errors import MotionInputError
from semoco_motion.train.loop import writes_step_logs
from semoco_motion.train.resume import rng_state, set_rng_state, this_rank_rng
from semoco_motion.train.schedule import adamw_warmup_cosine

#: Version of the ``checkpoint["semoco_generator"]`` entry.
CHECKPOINT_FORMAT = "semoco-generator-checkpoint/1"
PRESETS = ("lite", "base", "tiny")


def build_generator_config(
    preset: str = "lite",
    generator: dict[str, Any] | None = None,
    codebook_sizes: list[int] | None = None,
    text_dim: int | None = None,
    max_text_tokens: int | None = None,
) -> GeneratorConfig:
    """A preset (``lite``, ``base`` or ``tiny``) with field overrides and the data's sizes.

    Args:
        generator: :class:`GeneratorConfig` fields to override.
        codebook_sizes, text_dim, max_text_tokens: from the packets and the text store
            (None keeps the preset's).

    Raises:
        ValueError: unknown preset or field.
    """
    if preset not in PRESETS:
        raise ValueError(f"preset {preset!r}: expected one of {PRESETS}")
    data = {"codebook_sizes": codebook_sizes, "text_dim": text_dim, "max_text_tokens": max_text_tokens}
    overrides = {**(generator or {}), **{k: v for k, v in data.items() if v is not None}}
    base = getattr(GeneratorConfig, preset)().to_dict()
    return GeneratorConfig.from_dict({**base, **overrides})


class GeneratorModule(L.LightningModule):
    """The dual-axis model, its objective and its optimiser.

    Args:
        preset: ``lite``, ``base`` or ``tiny`` (:func:`build_generator_config`).
        generator: :class:`GeneratorConfig` overrides (e.g. ``{null_text_prob: 0.1}``).
        codebook_sizes, text_dim, max_text_tokens: linked from the data module by the CLI.
        loss: :class:`GeneratorLossWeights` overrides (e.g. ``{lambda_code_ramp_steps: 300}``).
        lr, weight_decay, betas: AdamW (paper: 2e-4, 0.01, (0.9, 0.95)).
        warmup_steps: linear warm-up steps (paper: 4,000) before the cosine.
        min_lr_ratio: final learning rate of the cosine, as a fraction of ``lr``.
    """

    def __init__(
        self,
        preset: str = "lite",
        generator: dict[str, Any] | None = None,
        codebook_sizes: list[int] | None = None,
        text_dim: int | None = None,
        max_text_tokens: int | None = None,
        loss: dict[str, Any] | None = None,
        lr: float = 2e-4,
        weight_decay: float = 0.01,
        betas: tuple[float, float] = (0.9, 0.95),
        warmup_steps: int = 4000,
        min_lr_ratio: float = 0.0,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.config = build_generator_config(preset, generator, codebook_sizes, text_dim, max_text_tokens)
        self.model = DualAxisLM(self.config)
        self.loss_weights = GeneratorLossWeights.from_dict(loss)
        if len(self.loss_weights.level_weights) != self.config.num_kinematic:
            raise ValueError(
                f"{len(self.loss_weights.level_weights)} level weights for {self.config.num_kinematic} levels"
            )
        self.lr, self.weight_decay, self.betas = lr, weight_decay, tuple(betas)
        self.warmup_steps, self.min_lr_ratio = warmup_steps, min_lr_ratio
        self.data_info: dict[str, Any] = {}
        self._pending_rng: dict[str, Any] | None = None
        self._val: dict[str, Tensor] = {}

    # --- set-up --------------------------------------------------------------------------

    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if dm is None or not hasattr(dm, "codebook_sizes"):
            return
        c = self.config
        if tuple(dm.codebook_sizes) != c.codebook_sizes:
            raise MotionInputError(
                f"{dm.packet_dir}: codebooks of {dm.codebook_sizes[:2]}... entries, but the model's tables have "
                f"{list(c.codebook_sizes[:2])}...: train on the packets the model was built for"
            )
        if c.text_conditioned == (dm.text_dim is None):
            raise MotionInputError(
                f"{dm.packet_dir}: a {'text-to-motion' if c.text_conditioned else 'prediction'} model needs "
                f"{'packets + a text store (data.packet_dir, data.text_store)' if c.text_conditioned else 'a prediction cache (data.prediction_dir)'}"
            )
        if c.text_conditioned and dm.text_dim != c.text_dim:
            raise MotionInputError(
                f"{dm.text_store}: {dm.text_dim}-D text features, but the model projects {c.text_dim}-D ones"
            )
        self.data_info = {
            "codec_id": dm.codec_id,
            "packets": dm.packet_info(),
            "text_encoder": {"id": dm.text_encoder_id, "width": dm.text_dim, "max_tokens": dm.max_text_tokens,
                             "store": dm.text_store},
            "max_packets": dm.max_packets,
            "uncaptioned": dm.uncaptioned,
        }  # fmt: skip

    # --- steps -----------------------------------------------------------------------------

    def forward(self, inputs: DualAxisInputs) -> DualAxisOutput:
        """The model's teacher-forced forward (shapes as :meth:`DualAxisLM.forward`)."""
        return self.model(*inputs)

    def drop_text(self, batch: dict[str, Any], train: bool) -> Tensor | None:
        """Rows whose text is the null-text token: Bernoulli(null_text_prob) in training, OR no caption."""
        if not self.config.text_conditioned:
            return None
        no_text = ~batch["has_text"].bool()
        if not train or self.config.null_text_prob <= 0:
            return no_text
        drawn = torch.rand(no_text.shape[0], device=no_text.device) < self.config.null_text_prob
        return drawn | no_text

    def _outputs(self, batch: dict[str, Any], train: bool) -> DualAxisOutput:
        text = batch["text"] if self.config.text_conditioned else None
        text_mask = batch["text_mask"] if self.config.text_conditioned else None
        # through forward, i.e. inside the strategy's wrapped call; the depth axis only where the
        # objective reads it (the predictor's loss_mask leaves out the observed prefix)
        depth_mask = self._loss_view(batch)["code_mask"]
        return self(
            DualAxisInputs(
                batch["codes"], batch["code_mask"], text, text_mask, self.drop_text(batch, train), depth_mask
            )
        )

    @staticmethod
    def _loss_view(batch: dict[str, Any]) -> dict[str, Any]:
        """The batch the objective sees: for the motion predictor, ``code_mask`` without the observed
        prefix (``loss_mask``: the prefix stays fixed and gets no loss, paper sup:motion-prediction)."""
        return {**batch, "code_mask": batch["loss_mask"]} if "loss_mask" in batch else batch

    def training_step(self, batch: dict[str, Any], batch_idx: int) -> Tensor:
        out = self._outputs(batch, train=True)
        terms = generator_loss(out, self._loss_view(batch), self.global_step, self.loss_weights)
        b = batch["codes"].shape[0]
        self.log("train/loss", terms["total"], prog_bar=True, batch_size=b)
        if writes_step_logs(self.trainer):
            self.log_dict({f"train/{k}": v for k, v in terms.items() if k != "total"}, batch_size=b)
        return terms["total"]

    def on_validation_epoch_start(self) -> None:
        self._val = {}

    def _val_names(self) -> list[str]:
        """Accumulated validation quantities: the same list on every rank, whatever its batches were."""
        levels = [f"{k}/kin{i:02d}" for i in range(1, self.config.num_kinematic + 1) for k in ("ce", "acc")]
        return ["total", "semantic", "code", "eos", "acc/semantic", "acc/eos", "acc/eos_end", *levels]

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        out = self._outputs(batch, train=False)
        # the full lambda_code: comparable across steps (see the module docstring)
        full = self.loss_weights.lambda_code_ramp_steps
        terms = generator_loss(out, self._loss_view(batch), max(full, self.global_step), self.loss_weights)
        # a rank's padding batch (data.PacketTextStream: equal step counts under DDP) weighs 0
        keep = batch["weight"].double() if "weight" in batch else 1.0
        packets = self._loss_view(batch)["code_mask"].sum().double() * keep
        eos_positions = batch["eos_mask"].sum().double() * keep
        ends = (batch["eos_target"] * batch["eos_mask"]).sum().double() * keep
        for name, value in terms.items():
            if name == "lambda_code":
                continue
            weight = {"eos": eos_positions, "acc/eos": eos_positions, "acc/eos_end": ends}.get(name, packets)
            add = torch.stack([value.detach().double() * weight, weight]).to(self.device)
            self._val[name] = self._val[name] + add if name in self._val else add

    def on_validation_epoch_end(self) -> None:
        names = self._val_names()
        zero = torch.zeros(2, dtype=torch.float64, device=self.device)
        # one collective for every term, on every rank: ranks may have run different numbers of
        # batches (shards differ in size), some none at all
        local = torch.stack([self._val.get(n, zero) for n in names])
        summed = self.trainer.strategy.reduce(local, reduce_op="sum")
        self._val = {}
        if float(summed[0, 1]) == 0:
            return
        values = {
            n: summed[i, 0] / summed[i, 1].clamp_min(1.0) for i, n in enumerate(names) if summed[i, 1] > 0
        }
        logged = {"val_loss": values.pop("total"), **{f"val/{k}": v for k, v in values.items()}}
        # already global; sync_dist only tells Lightning so (a mean of equal values)
        self.log_dict({k: v.float() for k, v in logged.items()}, sync_dist=True)

    # --- optimiser -----------------------------------------------------------------------------

    def configure_optimizers(self) -> dict[str, Any]:
        return adamw_warmup_cosine(
            self.model.parameters(), self.lr, self.betas, self.weight_decay, self.warmup_steps,
            self.min_lr_ratio, self.trainer.max_steps,
        )  # fmt: skip

    # --- checkpoints ---------------------------------------------------------------------------

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint["semoco_generator"] = {
            "format": CHECKPOINT_FORMAT,
            "generator_config": self.config.to_dict(),
            "loss_weights": self.loss_weights.to_dict(),
            "data": dict(self.data_info),
            "rng": gather_objects(rng_state()),  # collective under DDP: every rank saves
        }

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        entry = checkpoint.get("semoco_generator") or {}
        if entry.get("data") and not self.data_info:
            self.data_info = dict(entry["data"])
        # restored at the first training batch: Lightning draws from the generator in between
        # (DataLoader worker seeds), which the uninterrupted run did before step 0
        self._pending_rng = this_rank_rng(entry.get("rng"))

    def on_train_batch_start(self, batch: Any, batch_idx: int) -> None:
        if self._pending_rng is not None:
            set_rng_state(self._pending_rng)
            self._pending_rng = None
