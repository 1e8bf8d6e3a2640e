"""DualAxisLM: the semantic-first dual-axis motion language model (paper, "Dual-axis motion language model").

Two axes over a sequence of 16-code packets at 12.5 Hz:

* the temporal axis (:class:`TemporalTransformer`) reads text and past
  packets; its state ``h_t`` feeds a semantic head (q_sem of packet t) and an
  EOS head ("packet t would be the first after the clip");
* the depth axis (:class:`CodePredictor`) reads ``bridge(h_t)`` and packet
  t's codes so far and predicts its kinematic levels q_kin1 .. q_kin15.

Training is teacher-forced on both axes (:meth:`DualAxisLM.forward`);
sampling (``semoco_generator.infer.sampling``) drives the same modules through
their KV caches. The model draws no randomness itself: which rows lose their
text (classifier-free guidance) is the caller's ``drop_text``.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import torch
from torch import Tensor, nn

from semoco_generator.models.blocks import init_weights
from semoco_generator.models.code_predictor import CodePredictor
from semoco_generator.models.config import GeneratorConfig
from semoco_generator.models.temporal import TemporalTransformer


class DualAxisOutput(NamedTuple):
    """Teacher-forced outputs for ``codes [B, T, 16]``."""

    semantic_logits: Tensor  # [B, T, K_sem]    h_0 .. h_{T-1}: q_sem of packet t
    kinematic_logits: Tensor  # [B, T, 15, K]   q_kin1 .. q_kin15 of packet t
    eos_logits: Tensor  # [B, T + 1]            h_0 .. h_T (logits, not probabilities)
    hidden: Tensor  # [B, T + 1, width]


class DualAxisInputs(NamedTuple):
    """Teacher-forced inputs of :meth:`DualAxisLM.forward`, in its argument order (``model(*inputs)``;
    shapes there): what the training module passes through its own forward."""

    codes: Tensor  # long [B, T, 16]
    code_mask: Tensor  # bool [B, T]
    text: Tensor | None = None  # [B, L, C]
    text_mask: Tensor | None = None  # bool [B, L]
    drop_text: Tensor | None = None  # bool [B]
    depth_mask: Tensor | None = None  # bool [B, T]


class DualAxisLM(nn.Module):
    """Text-to-motion (or, with ``text_conditioned=False``, motion prediction) over packets."""

    def __init__(self, config: GeneratorConfig | None = None) -> None:
        super().__init__()
        c = self.config = config or GeneratorConfig()
        self.temporal = TemporalTransformer(c)
        self.semantic_head = nn.Linear(c.width, c.codebook_sizes[0], bias=False)
        self.eos_head = nn.Linear(c.width, 1, bias=False)
        self.code_predictor = CodePredictor(c)
        init_weights(self, c.init_std, c.layers)

    def forward(
        self,
        codes: Tensor,
        code_mask: Tensor,
        text: Tensor | None = None,
        text_mask: Tensor | None = None,
        drop_text: Tensor | None = None,
        depth_mask: Tensor | None = None,
    ) -> DualAxisOutput:
        """Teacher-forced logits on both axes.

        Args:
            codes: long ``[B, T, 16]`` (column 0 = q_sem); padded slots any valid code.
            code_mask: bool ``[B, T]``, a prefix of valid packets per row.
            text, text_mask: token features ``[B, L, C]`` and their prefix mask ``[B, L]``
                (None for the predictor).
            drop_text: bool ``[B]``, rows whose text is the null-text token.
            depth_mask: bool ``[B, T]``, the packets whose kinematic logits are wanted (default
                ``code_mask``): the predictor's observed prefix gets no loss, and the depth axis,
                which reads 16 positions per packet, is most of a training step's work.
        """
        hidden = self.temporal(codes, code_mask, text, text_mask, drop_text)  # [B, T + 1, W]
        b, t = codes.shape[:2]
        states = hidden[:, :t]
        wanted = code_mask.bool() if depth_mask is None else depth_mask.bool() & code_mask.bool()
        if bool(wanted.all()):
            kin = self.code_predictor(states.reshape(b * t, -1), codes.reshape(b * t, -1)).view(
                b, t, self.config.num_kinematic, -1
            )
        else:  # run the depth axis on the wanted packets only; the other slots keep zero logits
            flat = self.code_predictor(states[wanted], codes[wanted])
            kin = flat.new_zeros(b, t, *flat.shape[1:])
            kin[wanted] = flat
        return DualAxisOutput(self.semantic_head(states), kin, self.eos_head(hidden)[..., 0], hidden)

    @classmethod
    def from_pretrained(cls, directory: str | Path, device: str | torch.device = "cpu") -> DualAxisLM:
        """An exported model (``semoco-generator export``) in eval mode; neither Lightning nor pickle.

        Raises:
            MotionInputError: see :func:`semoco_generator.export.format.read_export`, or tensors that do
                not fit the recorded architecture.
        """
        from semoco_generator.export.format import CONFIG_NAME, WEIGHTS_NAME, read_export
        from semoco_motion.errors import MotionInputError

        meta, weights = read_export(directory)
        try:
            model = cls(GeneratorConfig.from_dict(meta["architecture"]))
        except (TypeError, ValueError) as e:
            raise MotionInputError(f"{Path(directory) / CONFIG_NAME}: bad architecture ({e})") from None
        try:
            model.load_state_dict(weights, strict=True)
        except RuntimeError as e:
            first = str(e).splitlines()[0]
            raise MotionInputError(
                f"{Path(directory) / WEIGHTS_NAME}: tensors do not fit the architecture ({first})"
            ) from None
        return model.to(device).eval()

    def count_parameters(self) -> int:
        """Trainable parameters (the frozen text encoder is not part of the module)."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)
