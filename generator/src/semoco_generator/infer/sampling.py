"""Sampling packets from a DualAxisLM: KV caches on both axes, classifier-free guidance, nucleus sampling.

One packet per temporal step (docs/reference.md, "Dual-axis generator",
"Sampling")::

    h_t  = temporal state (text, BOS, packets < t)
    stop if t >= min_packets and P(EOS | h_t) > eos_threshold      (or at a forced length)
    q_sem      ~ guided semantic logits of h_t
    q_kin1..15 ~ guided code-predictor logits, one level at a time
    h_{t+1} = temporal step with packet t

Classifier-free guidance runs the conditional rows and their null-text rows
in one batch (``[cond; uncond]``); every codebook's logits are combined as
``uncond + s (cond - uncond)`` and the one sampled code is fed to both rows,
so the two advance their caches together. ``cfg_scale = 1`` skips the null
rows (the guided logits would equal the conditional ones). The stopping rule
reads the conditional rows' EOS probability: EOS is a binary head, not a
codebook.

Per-codebook temperature (one value, or 16), top-k and top-p; temperature 0
is greedy. A row that has stopped keeps being stepped with padding (so the
batch stays rectangular) but its packets are trimmed; the loop ends when
every row has stopped. Everything random comes from one
:class:`torch.Generator`, so a seed reproduces the samples.

``use_cache=False`` recomputes both axes from scratch at every step: the
same logits (tested), for the benchmarks.

Motion prediction (``prefix``): the observed packets ``[B, P, 16]`` start the
causal history after BOS (paper sup:motion-prediction); they are run into the
temporal cache (or, uncached, into the recomputed sequence) before the first
sampled packet, and the returned packets are the continuation only.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from semoco_generator.models import DualAxisLM
from semoco_motion.errors import MotionInputError

#: Evaluation temperatures per codebook (q_sem, q_kin1 .. q_kin15), reference.md.
EVAL_TEMPERATURES: tuple[float, ...] = (0.9, 0.8, 0.8, 0.75, *([0.7] * 10), 0.6, 0.55)


@dataclass(frozen=True)
class SamplingConfig:
    """Sampling settings; defaults = the reference's interactive sampling (CFG 3.0, T 0.9, top-p 0.9).

    Attributes:
        cfg_scale: guidance scale s (1 = conditional only).
        temperature: one temperature, or one per codebook (16 values).
        top_k: keep the k most likely codes (None = all).
        top_p: keep the smallest set of codes whose probability reaches p (1 = all).
        eos_threshold: stop a row when P(EOS) exceeds this.
        min_packets: never stop before this many packets (no empty clip).
        max_packets: stop every row here.
        use_cache: KV caches on both axes (False recomputes everything per step).
    """

    cfg_scale: float = 3.0
    temperature: float | tuple[float, ...] = 0.9
    top_k: int | None = None
    top_p: float = 0.9
    eos_threshold: float = 0.5
    min_packets: int = 2
    max_packets: int = 300
    use_cache: bool = True

    @classmethod
    def evaluation(cls, **overrides: Any) -> SamplingConfig:
        """The evaluation protocol: CFG 4.0, the per-level temperatures (lengths are forced by the caller)."""
        return cls(**{"cfg_scale": 4.0, "temperature": EVAL_TEMPERATURES, **overrides})

    def temperatures(self, num_codes: int) -> tuple[float, ...]:
        t = self.temperature
        if isinstance(t, int | float):
            return (float(t),) * num_codes
        if len(t) != num_codes:
            raise ValueError(f"temperature needs 1 or {num_codes} values, got {len(t)}")
        return tuple(float(x) for x in t)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        if not isinstance(d["temperature"], int | float):
            d["temperature"] = list(d["temperature"])
        return d


def check_sampling(settings: SamplingConfig) -> SamplingConfig:
    """``settings`` with its guidance scale, temperature and top-p checked (as floats).

    The one check of every command that samples (``sample``, ``predict``,
    ``evaluate-prediction``, the ``serve`` page), done by the commands' options
    (:mod:`semoco_generator.options`).

    Valid: a guidance scale ``s >= 0`` (``uncond + s (cond - uncond)``: 1 is
    no guidance, above 1 guides, 0 samples the null text alone, between them
    blends towards it); one temperature ``> 0`` (no greedy decoding from a
    command: the K samples of one prompt would all be the same); a top-p
    in ``(0, 1]`` (1 keeps every code). Every value finite.

    Raises:
        MotionInputError: a value outside these ranges, named by its field.
    """
    cfg_scale, temperature, top_p = settings.cfg_scale, settings.temperature, settings.top_p
    if not (math.isfinite(cfg_scale) and cfg_scale >= 0):
        raise MotionInputError(f"CFG scale {cfg_scale:g}: must be a finite number >= 0 (1 = no guidance)")
    if not isinstance(temperature, int | float):
        raise MotionInputError(f"temperature {temperature}: one number for every codebook")
    if not (math.isfinite(temperature) and temperature > 0):
        raise MotionInputError(f"temperature {temperature:g}: must be a positive number")
    if not (0 < top_p <= 1):
        raise MotionInputError(f"top-p {top_p:g}: must be in (0, 1] (1 keeps every code)")
    return dataclasses.replace(
        settings, cfg_scale=float(cfg_scale), temperature=float(temperature), top_p=float(top_p)
    )


def checked_sampling(
    cfg_scale: float = SamplingConfig.cfg_scale,
    temperature: float = SamplingConfig.temperature,
    top_p: float = SamplingConfig.top_p,
    **fields: Any,
) -> SamplingConfig:
    """The :class:`SamplingConfig` of a guidance scale, a temperature and a top-p, checked by
    :func:`check_sampling`; ``fields`` are the other :class:`SamplingConfig` fields, not checked.

    Raises:
        MotionInputError: a value outside the ranges of :func:`check_sampling`.
    """
    return check_sampling(SamplingConfig(cfg_scale=cfg_scale, temperature=temperature, top_p=top_p, **fields))


def filter_logits(logits: Tensor, top_k: int | None, top_p: float) -> Tensor:
    """Set the logits outside the top-k and outside the top-p nucleus to -inf (``[N, K]``)."""
    if top_k is not None and 0 < top_k < logits.shape[-1]:
        kth = logits.topk(top_k, dim=-1).values[..., -1:]
        logits = logits.masked_fill(logits < kth, float("-inf"))
    if top_p < 1.0:
        sorted_logits, order = logits.sort(dim=-1, descending=True)
        cum = sorted_logits.softmax(-1).cumsum(-1)
        # drop a code when the codes before it already reach top_p (the most likely one always stays)
        drop_sorted = (cum - sorted_logits.softmax(-1)) >= top_p
        drop = drop_sorted.scatter(-1, order, drop_sorted)
        logits = logits.masked_fill(drop, float("-inf"))
    return logits


def sample_codes(
    logits: Tensor, temperature: float, top_k: int | None, top_p: float, generator: torch.Generator
) -> Tensor:
    """One code per row from ``logits [N, K]`` -> long ``[N]``."""
    if temperature <= 0:
        return logits.argmax(-1)
    probs = filter_logits(logits.float() / temperature, top_k, top_p).softmax(-1)
    return torch.multinomial(probs, 1, generator=generator)[:, 0]


def guide(logits: Tensor, batch: int, scale: float) -> Tensor:
    """``[2B, K]`` (cond rows then null rows) -> guided ``[B, K]``; ``[B, K]`` passes through."""
    if logits.shape[0] == batch:
        return logits
    cond, uncond = logits[:batch], logits[batch:]
    return uncond + scale * (cond - uncond)


class _Recompute:
    """Both axes recomputed from scratch at each step (``use_cache=False``); same interface as the caches."""

    def __init__(self, model: DualAxisLM, text, text_mask, drop_text, rows: int, prefix=None) -> None:
        self.model, self.text, self.text_mask, self.drop_text = model, text, text_mask, drop_text
        device = model.eos_head.weight.device
        self.codes = (
            torch.zeros(rows, 0, model.config.num_codes, dtype=torch.long, device=device)
            if prefix is None
            else prefix.to(device)
        )

    def hidden(self) -> Tensor:
        mask = torch.ones(self.codes.shape[:2], dtype=torch.bool, device=self.codes.device)
        return self.model.temporal(self.codes, mask, self.text, self.text_mask, self.drop_text)[:, -1]

    def append(self, packet: Tensor) -> None:
        self.codes = torch.cat([self.codes, packet[:, None]], dim=1)


@torch.no_grad()
def sample_packets(
    model: DualAxisLM,
    text: Tensor | None,
    text_mask: Tensor | None,
    settings: SamplingConfig | None = None,
    *,
    lengths: Tensor | list[int] | None = None,
    batch: int | None = None,
    generator: torch.Generator | None = None,
    drop_text: Tensor | None = None,
    prefix: Tensor | None = None,
    on_packet: Callable[[int, Tensor, Tensor], None] | None = None,
) -> list[Tensor]:
    """Sample one packet sequence per prompt.

    Args:
        text, text_mask: token features ``[B, L, C]`` and prefix mask ``[B, L]``
            (None for the motion predictor, then give ``batch``).
        settings: :class:`SamplingConfig`.
        lengths: forced lengths in packets ``[B]`` (EOS ignored), or None to stop at EOS.
        generator: the random source (seeded by the caller).
        drop_text: bool ``[B]``: sample these rows with the null text (the "no text" floor).
        prefix: long ``[B, P, 16]`` observed packets that start the causal history after BOS
            (motion prediction); ``lengths`` and EOS then count the continuation only.
        on_packet: called after each temporal step as ``on_packet(t, packets [B, 16], kept [B] bool)``
            (CPU tensors; ``kept`` is false for rows that have already stopped, whose packet t is
            trimmed), so that a caller can decode while sampling goes on (the streaming viewer);
            it changes nothing sampled, and an exception it raises ends the sampling.

    Returns:
        ``B`` long tensors ``[T_b, 16]`` on the CPU (the continuation, without the prefix).
    """
    s = settings or SamplingConfig()
    c = model.config
    device = model.eos_head.weight.device
    b = int(text.shape[0]) if text is not None else int(batch or 1)
    temps = s.temperatures(c.num_codes)
    if lengths is not None:
        lengths = torch.as_tensor(lengths, dtype=torch.long)
        if lengths.shape != (b,) or int(lengths.min()) < 1:
            raise ValueError(f"lengths must be {b} positive packet counts, got {lengths.tolist()}")
    limit = int(lengths.max()) if lengths is not None else s.max_packets
    observed = 0
    if prefix is not None:
        if prefix.ndim != 3 or prefix.shape[0] != b or prefix.shape[2] != c.num_codes:
            raise ValueError(f"prefix must be [{b}, P, {c.num_codes}], got {tuple(prefix.shape)}")
        observed = int(prefix.shape[1])
        prefix = prefix.long().to(device)
    if observed + limit > c.max_packets:
        raise ValueError(f"{observed} + {limit} packets exceed the model's {c.max_packets}")
    guided = c.text_conditioned and s.cfg_scale != 1.0
    rows = 2 * b if guided else b
    if c.text_conditioned:
        drop = (
            torch.zeros(b, dtype=torch.bool, device=device)
            if drop_text is None
            else drop_text.to(device).bool()
        )
        text, text_mask = text.to(device), text_mask.to(device)
        if guided:
            text, text_mask = torch.cat([text, text]), torch.cat([text_mask, text_mask])
            drop = torch.cat([drop, torch.ones_like(drop)])
    else:
        drop = None

    if s.use_cache:
        ell = min(text.shape[1], c.max_text_tokens) if c.text_conditioned else 0
        cache = model.temporal.new_cache(
            rows, max(ell, 1 if c.text_conditioned else 0) + 1 + observed + limit
        )
        h = model.temporal.prefill(cache, rows, text, text_mask, drop)
        for i in range(observed):  # the observed packets, after BOS
            h = model.temporal.step(cache, torch.cat([prefix[:, i]] * (rows // b)))
    else:
        rows_prefix = None if prefix is None else torch.cat([prefix] * (rows // b))
        recompute = _Recompute(model, text, text_mask, drop, rows, rows_prefix)
        h = recompute.hidden()

    out = torch.zeros(b, limit, c.num_codes, dtype=torch.long)
    final = torch.full((b,), limit, dtype=torch.long) if lengths is None else lengths.clone()
    done = torch.zeros(b, dtype=torch.bool)
    for t in range(limit):
        if lengths is None and t >= s.min_packets:
            p_eos = torch.sigmoid(model.eos_head(h[:b]).float()[:, 0]).cpu()
            stop = ~done & (p_eos > s.eos_threshold)
            final[stop] = t
            done |= stop
        else:
            done |= final <= t
        if bool(done.all()):
            break
        packet = _sample_packet(model, h, b, s, temps, generator)  # [B, 16] on device
        out[:, t] = packet.cpu()
        if on_packet is not None:
            on_packet(t, out[:, t].clone(), ~done)
        both = torch.cat([packet, packet]) if guided else packet
        if s.use_cache:
            h = model.temporal.step(cache, both)
        else:
            recompute.append(both)
            h = recompute.hidden()
    return [out[i, : int(final[i])].clone() for i in range(b)]


def _sample_packet(
    model: DualAxisLM, h: Tensor, b: int, s: SamplingConfig, temps: tuple[float, ...], generator
) -> Tensor:
    """Sample q_sem, then q_kin1 .. q_kin15 on the depth axis, from states ``h [rows, W]`` -> ``[B, 16]``."""
    scale = s.cfg_scale
    duplicate = h.shape[0] != b

    def draw(logits: Tensor, column: int) -> Tensor:
        return sample_codes(guide(logits.float(), b, scale), temps[column], s.top_k, s.top_p, generator)

    def both(code: Tensor) -> Tensor:
        return torch.cat([code, code]) if duplicate else code

    codes = [draw(model.semantic_head(h), 0)]
    predictor = model.code_predictor
    if s.use_cache:
        cache = predictor.new_cache(h.shape[0])
        logits = predictor.start(cache, h, both(codes[0]))
        for level in range(1, model.config.num_codes):
            codes.append(draw(logits, level))
            if level < model.config.num_kinematic:
                logits = predictor.step(cache, level, both(codes[-1]))
    else:
        for level in range(1, model.config.num_codes):
            partial = torch.stack(codes + [codes[0]] * (model.config.num_codes - len(codes)), dim=1)
            logits = predictor(h, both(partial))[:, level - 1]
            codes.append(draw(logits, level))
    return torch.stack(codes, dim=1)
