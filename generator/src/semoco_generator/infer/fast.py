"""The fast CPU sampling path: a fused, inference-only copy of a DualAxisLM in fp32, bf16 or int8.

At batch 1-2 (one prompt, with or without its CFG null row) every sampling
step is a matrix-vector product, so a packet costs what its weights take to
stream from memory: the temporal stack once and the depth decoder once per
kinematic level (15 times; paper, "Dual-axis motion language model").
:func:`fast_model` builds a model that reads fewer bytes per packet and does
less Python work per layer:

* q/k/v of every attention are one matrix, the SwiGLU gate and up one
  matrix (one read of the input, one kernel call instead of three or two);
* the rotary rows are gathered once per forward, not per layer and per
  projection; the depth axis's 16 positions are fixed, so their rows are
  precomputed;
* the 16 packet embedding tables of the temporal axis are one table read
  at offset codes (one gather instead of 16 and 15 adds); the depth axis's
  15 output heads are 15 linear layers, so that they quantise like the rest;
* ``precision="fp32"`` on the CPU: every linear layer of both axes a
  :class:`~semoco_generator.infer.layers.PackedLinear` (the weights packed for the matrix-vector kernel of
  :mod:`~semoco_generator.infer.kernels`, which streams them near the memory's
  bandwidth; torch's own ``nn.Linear`` where the kernel cannot be built);
* ``precision="bf16"``: every matrix and the activations in bfloat16 (half
  the bytes; on an AVX2 CPU without native bf16 arithmetic the conversion
  can cost what the bytes save: ``bench_sampling`` measures it);
* ``precision="int8"``: int8 weights (one scale per output row and 64 inputs) against int16
  activations (one scale per row and call) in the same kernel
  (:class:`Int8Linear`): a quarter of fp32's bytes, and the activations keep
  15 bits; the embeddings, norms, EOS head and text projection stay fp32. The
  fastest path here and the closest to fp32 of the int8 ones;
* ``precision="int8-dynamic"``: torch's dynamic int8 (:class:`DynamicInt8Linear`,
  ``quantized::linear_dynamic``, the ``x86`` engine), which needs no compiler:
  its activations get 8 bits where the kernel sums without saturating (VNNI's
  32-bit dot products: :func:`full_range_int8` probes it), else 7 bits
  (``reduce_range``: AVX2's pairwise 16-bit sums would saturate), which costs
  it agreement with fp32.

The KV caches are the model's own (:class:`~semoco_generator.models.KVCache`,
preallocated to the sequence's length, written in place), and the sampling
loop is :func:`~semoco_generator.infer.sampling.sample_packets` unchanged:
the fast model has the same ``temporal`` / ``code_predictor`` / head
interface as :class:`~semoco_generator.models.DualAxisLM` for cached decoding
(not for teacher-forced training or ``use_cache=False``). In fp32 its logits
equal the reference's within float rounding (tested: 1e-5 relative, the same
codes under greedy decoding); bf16 and int8 trade accuracy for speed,
measured by :func:`agreement` (per-step top-1 agreement and mean KL against
fp32) and reported by ``bench_sampling``.
"""

from __future__ import annotations

import copy
import dataclasses

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from semoco_generator.infer import kernels
from semoco_generator.infer.layers import DynamicInt8Linear, Int8Linear, PackedLinear, full_range_int8
from semoco_generator.models import (
    CodePredictor,
    DualAxisLM,
    KVCache,
    TemporalCache,
    TemporalTransformer,
    TransformerBlock,
)
from semoco_motion.errors import MotionInputError

#: ``precision`` values: ``reference`` is the unfused DualAxisLM itself (what training evaluates).
PRECISIONS: tuple[str, ...] = ("fp32", "bf16", "int8", "int8-dynamic")
ALL_PRECISIONS: tuple[str, ...] = ("reference", *PRECISIONS)


def check_precision(precision: str) -> str:
    """``precision`` if it is one of :data:`ALL_PRECISIONS`.

    Raises:
        MotionInputError: another value, named by its field.
    """
    if precision not in ALL_PRECISIONS:
        raise MotionInputError(f"precision {precision!r}: expected one of {', '.join(ALL_PRECISIONS)}")
    return precision


def _linear(*weights: Tensor) -> nn.Linear:
    """One bias-free linear layer whose weight is ``weights`` stacked on the output axis."""
    w = torch.cat([x.detach() for x in weights], dim=0)
    layer = nn.Linear(w.shape[1], w.shape[0], bias=False, device=w.device, dtype=w.dtype)
    layer.weight.data.copy_(w)
    return layer


def _rotate(x: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
    """Rotate-half RoPE (``models.blocks.RotaryEmbedding``) with the rows already gathered."""
    x1, x2 = x.chunk(2, dim=-1)
    return torch.cat((x1 * cos - x2 * sin, x2 * cos + x1 * sin), dim=-1)


def _cached_only(self, *args, **kwargs):
    """The fast modules' ``forward``: they decode with KV caches only, never teacher-forced."""
    raise TypeError("a fast model samples with its KV caches only (sample_packets with use_cache=True)")


class FusedBlock(nn.Module):
    """A :class:`~semoco_generator.models.TransformerBlock` with fused q/k/v and gate/up matrices.

    Same arithmetic as the block it copies (pre-norm, QK-norm, RoPE, grouped-query attention,
    SwiGLU), with the rotary rows ``cos, sin [B or 1, 1, S, D/2]`` passed in.
    """

    def __init__(self, block: TransformerBlock) -> None:
        super().__init__()
        a = block.attn
        self.heads, self.kv_heads, self.head_dim = a.heads, a.kv_heads, a.head_dim
        self.width = block.attn_norm.weight.shape[0]
        self.eps = block.attn_norm.eps
        self.attn_norm = nn.Parameter(block.attn_norm.weight.detach().clone())
        self.ffn_norm = nn.Parameter(block.ffn_norm.weight.detach().clone())
        # QK-norm's two weights as one [H + KV, D] table: q's and k's heads are normed and rotated
        # in one call each (the same per-head arithmetic, half the small kernels)
        qk_weight = [
            a.q_norm.weight.detach().expand(a.heads, -1),
            a.k_norm.weight.detach().expand(a.kv_heads, -1),
        ]
        self.qk_norm = nn.Parameter(torch.cat(qk_weight).clone())
        self.qk_eps = a.q_norm.eps
        self.qkv = _linear(a.q_proj.weight, a.k_proj.weight, a.v_proj.weight)
        self.o_proj = _linear(a.o_proj.weight)
        self.gate_up = _linear(block.ffn.gate.weight, block.ffn.up.weight)
        self.down = _linear(block.ffn.down.weight)
        self.hidden = block.ffn.gate.weight.shape[0]
        self.kernel_weights: tuple | None = None

    def use_kernel_step(self) -> None:
        """Run one-position steps as one call of the kernel's ``block_step`` (the four matrices must be
        :class:`~semoco_generator.infer.layers.PackedLinear` or :class:`Int8Linear`): the same arithmetic without the per-op Python
        and dispatch work, which at batch 1-2 costs about what the small ops compute."""
        layers = (self.qkv, self.o_proj, self.gate_up, self.down)
        if not all(isinstance(m, PackedLinear | Int8Linear) for m in layers):
            raise TypeError("block_step needs packed or int8 matrices")
        self.kernel_weights = tuple(x for m in layers for x in (m.packed, getattr(m, "scale", None)))

    def forward(
        self, x: Tensor, cos: Tensor, sin: Tensor, cache: KVCache, mask: Tensor | None, is_causal: bool
    ) -> Tensor:
        b, s, _ = x.shape
        if s == 1 and self.kernel_weights is not None:
            return self._kernel_step(x, cos, sin, cache, mask)
        h = F.rms_norm(x, (self.width,), self.attn_norm, self.eps)
        qk, v = (
            self.qkv(h)
            .view(b, s, -1, self.head_dim)
            .split((self.heads + self.kv_heads, self.kv_heads), dim=2)
        )
        qk = F.rms_norm(qk, (self.head_dim,), None, self.qk_eps) * self.qk_norm
        q, k = _rotate(qk.transpose(1, 2), cos, sin).split((self.heads, self.kv_heads), dim=1)
        k, v = cache.append(k, v.transpose(1, 2))
        out = F.scaled_dot_product_attention(
            q,
            k,
            v,
            attn_mask=mask,
            is_causal=is_causal and mask is None,
            enable_gqa=self.heads != self.kv_heads,
        )
        x = x + self.o_proj(out.transpose(1, 2).reshape(b, s, self.heads * self.head_dim))
        gate, up = self.gate_up(F.rms_norm(x, (self.width,), self.ffn_norm, self.eps)).split(
            self.hidden, dim=-1
        )
        return x + self.down(F.silu(gate) * up)

    def _kernel_step(
        self, x: Tensor, cos: Tensor, sin: Tensor, cache: KVCache, mask: Tensor | None
    ) -> Tensor:
        """:meth:`forward` at one position ``x [B, 1, W]``, in the kernel (``mask [B, 1, 1, slot + 1]``)."""
        b, slot = x.shape[0], cache.length
        if slot >= cache.capacity:
            raise RuntimeError(f"KV cache full: {slot} + 1 > {cache.capacity}")
        valid = None if mask is None else mask.reshape(b, -1)
        half = cos.shape[-1]
        y = kernels.gemv().block_step(
            x.reshape(b, -1), self.attn_norm, self.ffn_norm, self.qk_norm, self.eps, self.qk_eps,
            *self.kernel_weights, cos.reshape(-1, half), sin.reshape(-1, half), cache.k, cache.v, slot, valid,
            self.heads, self.kv_heads, self.head_dim, self.hidden,
        )  # fmt: skip
        cache.length = slot + 1
        return y.view(b, 1, -1)


class FastTemporal(nn.Module):
    """The temporal axis for cached decoding: ``new_cache``, ``prefill``, ``step`` as
    :class:`~semoco_generator.models.TemporalTransformer`'s."""

    def __init__(self, temporal: TemporalTransformer, dtype: torch.dtype) -> None:
        super().__init__()
        c = self.config = temporal.config
        self.dtype = dtype
        # the text path (embed_text: text projection, null token, BOS) without the blocks, which the
        # fused ones replace; read once per prompt
        self.text_path = TemporalTransformer(dataclasses.replace(c, layers=0)).eval()
        own = {k: v for k, v in temporal.state_dict().items() if not k.startswith("blocks.")}
        self.text_path.load_state_dict(own, strict=True)
        tables = [e.weight.detach() for e in temporal.packet_embeddings]
        self.register_buffer("table", torch.cat(tables).to(dtype), persistent=False)
        sizes = torch.tensor([0] + [t.shape[0] for t in tables[:-1]], device=self.table.device)
        self.register_buffer("offsets", sizes.cumsum(0), persistent=False)
        self.register_buffer("cos", temporal.rope.cos.to(dtype), persistent=False)
        self.register_buffer("sin", temporal.rope.sin.to(dtype), persistent=False)
        self.blocks = nn.ModuleList(FusedBlock(b) for b in temporal.blocks)
        self.norm = self.text_path.norm

    forward = _cached_only

    def new_cache(self, batch: int, capacity: int) -> TemporalCache:
        """An empty cache for ``batch`` rows and ``capacity`` slots, in the blocks' dtype."""
        c, device = self.config, self.table.device
        if capacity > c.max_seq_len:
            raise ValueError(f"cache of {capacity} slots exceeds max_seq_len {c.max_seq_len}")
        layers = [KVCache(batch, c.kv_heads, capacity, c.head_dim, device, self.dtype) for _ in self.blocks]
        return TemporalCache(layers, torch.zeros(batch, capacity, dtype=torch.bool, device=device),
                             torch.zeros(batch, dtype=torch.long, device=device))  # fmt: skip

    def _run(self, x: Tensor, positions: Tensor, mask: Tensor | None, cache: TemporalCache) -> Tensor:
        """The blocks over ``x [B, S, W]``, then the final norm of the last position -> ``[B, W]`` fp32."""
        cos, sin = self.cos[positions].unsqueeze(1), self.sin[positions].unsqueeze(1)  # once for every layer
        for block, layer_cache in zip(self.blocks, cache.layers, strict=True):
            x = block(x, cos, sin, layer_cache, mask, False)
        return self.norm(x[:, -1].float())

    def prefill(self, cache: TemporalCache, batch: int, text=None, text_mask=None, drop_text=None) -> Tensor:
        """``[text | BOS]`` into an empty cache -> ``h_0 [B, width]`` (fp32)."""
        if cache.length:
            raise RuntimeError("prefill needs an empty cache")
        ref = self.text_path
        tokens, text_valid = ref.embed_text(batch, text, text_mask, drop_text)
        ell = tokens.shape[1]
        x = torch.cat([tokens, ref.bos.to(tokens.dtype).expand(batch, 1, -1)], dim=1).to(self.dtype)
        text_len = text_valid.sum(1)
        positions = torch.cat(
            [torch.arange(ell, device=x.device).expand(batch, ell), text_len[:, None]], dim=1
        )
        mask = ref.attention_mask(text_valid, 1) if ell else None  # the predictor: BOS alone
        h = self._run(x, positions, mask, cache)
        cache.key_valid[:, :ell] = text_valid
        cache.key_valid[:, ell] = True
        cache.next_position = text_len + 1
        return h

    def step(self, cache: TemporalCache, codes: Tensor) -> Tensor:
        """One packet per row (``codes [B, 16]``) -> the state after it ``[B, width]`` (fp32)."""
        x = self.table[codes + self.offsets].sum(1, keepdim=True)  # [B, 1, W]
        slot = cache.length
        cache.key_valid[:, slot] = True
        mask = cache.key_valid[:, None, None, : slot + 1]
        h = self._run(x, cache.next_position[:, None], mask, cache)
        cache.next_position = cache.next_position + 1
        return h


class FastCodePredictor(nn.Module):
    """The depth axis for cached decoding: ``new_cache``, ``start``, ``step`` as
    :class:`~semoco_generator.models.CodePredictor`'s."""

    def __init__(self, predictor: CodePredictor, dtype: torch.dtype) -> None:
        super().__init__()
        self.config = predictor.config
        self.dtype = dtype
        self.bridge = (
            nn.Identity() if isinstance(predictor.bridge, nn.Identity) else _linear(predictor.bridge.weight)
        )
        self.inputs = copy.deepcopy(predictor.inputs)  # one row gathered per level: fp32, cast per row
        # the 16 positions are fixed: rotary rows [1, 1, S, D/2] per start/step
        cos, sin = predictor.rope.cos.to(dtype), predictor.rope.sin.to(dtype)
        self.register_buffer("cos", cos[None, None], persistent=False)  # [1, 1, 16, D/2]
        self.register_buffer("sin", sin[None, None], persistent=False)
        self.blocks = nn.ModuleList(FusedBlock(b) for b in predictor.blocks)
        self.norm = copy.deepcopy(predictor.norm)
        self.heads = nn.ModuleList(_linear(w) for w in predictor.heads.detach())

    forward = _cached_only

    def new_cache(self, batch: int) -> list[KVCache]:
        c, p = self.config, self.norm.weight
        return [KVCache(batch, c.depth_kv_heads, c.num_codes, c.depth_head_dim, p.device, self.dtype)
                for _ in self.blocks]  # fmt: skip

    def _stack(self, x: Tensor, first: int, cache: list[KVCache], is_causal: bool) -> Tensor:
        s = x.shape[1]
        cos, sin = self.cos[:, :, first : first + s], self.sin[:, :, first : first + s]
        for block, layer_cache in zip(self.blocks, cache, strict=True):
            x = block(x, cos, sin, layer_cache, None, is_causal)
        return x

    def _run(self, x: Tensor, first: int, cache: list[KVCache], is_causal: bool, level: int) -> Tensor:
        if x.shape[1] > 1 and is_causal and self.blocks[0].kernel_weights is not None:
            # causal positions one at a time attend to what they would together: each a kernel step
            for i in range(x.shape[1] - 1):
                self._stack(x[:, i : i + 1], first + i, cache, False)
            first, x, is_causal = first + x.shape[1] - 1, x[:, -1:], False
        x = self._stack(x, first, cache, is_causal)
        return self.heads[level](self.norm(x[:, -1].float()).to(self.dtype)).float()

    def start(self, cache: list[KVCache], h: Tensor, semantic: Tensor) -> Tensor:
        """Positions 0-1 (``bridge(h)``, ``emb(q_sem)``) -> logits of q_kin1 ``[N, K]`` (fp32)."""
        x = torch.stack([self.bridge(h.to(self.dtype)), self.inputs[0](semantic).to(self.dtype)], dim=1)
        return self._run(x, 0, cache, True, 0)

    def step(self, cache: list[KVCache], level: int, code: Tensor) -> Tensor:
        """Feed ``q_kin_level [N]`` (level 1..14) -> logits of ``q_kin_{level+1}`` ``[N, K]`` (fp32)."""
        return self._run(self.inputs[level](code)[:, None].to(self.dtype), level + 1, cache, False, level)


class FastDualAxisLM(nn.Module):
    """What :func:`~semoco_generator.infer.sampling.sample_packets` reads of a DualAxisLM, fused.

    Attributes: ``config``, ``precision``, ``temporal`` (:class:`FastTemporal`),
    ``code_predictor`` (:class:`FastCodePredictor`), ``semantic_head``, ``eos_head``.
    """

    def __init__(self, model: DualAxisLM, precision: str) -> None:
        super().__init__()
        dtype = torch.bfloat16 if precision == "bf16" else torch.float32
        self.config, self.precision = model.config, precision
        self.temporal = FastTemporal(model.temporal, dtype)
        self.code_predictor = FastCodePredictor(model.code_predictor, dtype)
        self.semantic_head = _linear(model.semantic_head.weight)
        self.eos_head = copy.deepcopy(model.eos_head)  # one output: fp32 whatever the precision
        if dtype != torch.float32:
            for m in (*self.temporal.blocks, *self.code_predictor.blocks, *self.code_predictor.heads,
                      self.code_predictor.bridge):  # fmt: skip
                m.to(dtype)
        if precision == "fp32" and self.semantic_head.weight.device.type == "cpu" and kernels.available():
            _swap_linears(self, PackedLinear)
        elif precision == "int8":
            _swap_linears(self, Int8Linear)
        elif precision == "int8-dynamic":
            if "x86" in torch.backends.quantized.supported_engines:
                torch.backends.quantized.engine = "x86"
            _swap_linears(self, DynamicInt8Linear)
        if isinstance(
            self.semantic_head, PackedLinear | Int8Linear
        ):  # the kernel's layers: its block steps too
            for block in (*self.temporal.blocks, *self.code_predictor.blocks):
                block.use_kernel_step()

    forward = _cached_only


def _swap_linears(model: FastDualAxisLM, layer: type[nn.Module]) -> None:
    """``layer(weight)`` for every linear layer of both axes' blocks, the code heads, the semantic head and
    the bridge (the EOS head, one output, stays fp32)."""

    def swap(parent: nn.Module) -> None:
        for name, child in parent.named_children():
            if isinstance(child, nn.Linear):
                setattr(parent, name, layer(child.weight))
            else:
                swap(child)

    for parent in (*model.temporal.blocks, *model.code_predictor.blocks, model.code_predictor.heads):
        swap(parent)
    model.semantic_head = layer(model.semantic_head.weight)
    if isinstance(model.code_predictor.bridge, nn.Linear):
        model.code_predictor.bridge = layer(model.code_predictor.bridge.weight)


def precision_of(model: nn.Module) -> str:
    """The sampling path a model runs (:data:`ALL_PRECISIONS`), for the reports: a fast model's precision,
    ``reference`` for the DualAxisLM itself."""
    return model.precision if isinstance(model, FastDualAxisLM) else "reference"


@torch.no_grad()
def fast_model(model: DualAxisLM, precision: str = "fp32") -> DualAxisLM | FastDualAxisLM:
    """The model to sample with at ``precision`` (:data:`ALL_PRECISIONS`); ``reference`` returns
    ``model`` itself. The reference model is left as it was (the fast one copies its weights).

    Raises:
        MotionInputError: an unknown precision, or int8 where its kernel cannot be built.
    """
    check_precision(precision)
    if precision == "reference":
        return model
    try:
        return FastDualAxisLM(model.eval(), precision).eval().requires_grad_(False)
    except kernels.KernelBuildError as err:
        raise MotionInputError(f"precision {precision}: {err}; int8-dynamic needs no compiler") from err


# --- what the fast path costs and what it changes ---------------------------------------------


def _weight_bytes(module: nn.Module) -> int:
    """Bytes of the weight matrices of ``module``'s linear layers (int8 ones with their per-channel
    scales and zero points)."""
    total = 0
    for m in module.modules():
        if isinstance(m, PackedLinear | Int8Linear | DynamicInt8Linear):
            total += m.weight_bytes
        elif isinstance(m, nn.Linear):
            total += m.weight.numel() * m.weight.element_size()
    return total


def bytes_per_packet(model: DualAxisLM | FastDualAxisLM) -> dict[str, int]:
    """Weight bytes one sampled packet reads, per module: each matrix once per step that multiplies it
    (the temporal stack and semantic/EOS heads once, the depth stack once per level, each depth head
    once), plus the embedding rows gathered (16 on the temporal axis, 15 on the depth axis). KV-cache
    reads are not counted (under 1% of a packet's bytes at Lite's sizes and 10 s of motion)."""
    c = model.config
    t, p = model.temporal, model.code_predictor
    emb_t = sum(e.weight.shape[1] * e.weight.element_size() for e in model_packet_tables(model))
    emb_d = c.num_kinematic * p.inputs[0].weight.shape[1] * p.inputs[0].weight.element_size()
    heads = (
        _weight_bytes(p.heads) if isinstance(p.heads, nn.Module) else p.heads.numel() * p.heads.element_size()
    )
    return {
        "temporal blocks (x1)": _weight_bytes(t.blocks),
        "semantic + EOS heads (x1)": _weight_bytes(model.semantic_head) + _weight_bytes(model.eos_head),
        "bridge (x1)": _weight_bytes(p.bridge),
        f"depth blocks (x{c.num_kinematic})": c.num_kinematic * _weight_bytes(p.blocks),
        f"depth heads (1 of {c.num_kinematic} per level)": heads,
        "embedding rows gathered": emb_t + emb_d,
    }


def model_packet_tables(model: DualAxisLM | FastDualAxisLM) -> list[nn.Embedding]:
    """The temporal axis's 16 packet embedding tables (the reference module's, in either model)."""
    temporal = model.temporal.text_path if isinstance(model, FastDualAxisLM) else model.temporal
    return list(temporal.packet_embeddings)


@torch.no_grad()
def agreement(
    reference: DualAxisLM, candidate: DualAxisLM | FastDualAxisLM, text: Tensor | None, text_mask: Tensor | None,
    packets: int, cfg_scale: float = 3.0,
) -> dict[str, float]:  # fmt: skip
    """Per-step top-1 agreement and mean KL(reference || candidate) of the guided code distributions.

    Both models decode greedily along the reference's codes (teacher-forced by the reference), so
    every step compares the two on the same history: ``packets`` packets x 16 codes per row, the
    semantic code from the temporal state and 15 kinematic ones from the depth axis, guided with
    ``cfg_scale`` (conditional and null-text rows in one batch) when the model reads text.
    """
    from semoco_generator.infer.sampling import guide

    c = reference.config
    b = int(text.shape[0]) if text is not None else 1
    guided = c.text_conditioned and cfg_scale != 1.0
    rows = 2 * b if guided else b
    drop = None
    if c.text_conditioned:
        drop = torch.zeros(b, dtype=torch.bool)
        if guided:
            text, text_mask, drop = torch.cat([text, text]), torch.cat([text_mask, text_mask]), torch.cat(
                [drop, torch.ones_like(drop)])  # fmt: skip
    ell = min(text.shape[1], c.max_text_tokens) if c.text_conditioned else 0
    capacity = max(ell, 1 if c.text_conditioned else 0) + 1 + packets
    models = (reference, candidate)
    caches = [m.temporal.new_cache(rows, capacity) for m in models]
    hs = [
        m.temporal.prefill(cache, rows, text, text_mask, drop)
        for m, cache in zip(models, caches, strict=True)
    ]
    same, kls, n = 0, 0.0, 0

    def compare(logits: list[Tensor]) -> Tensor:
        nonlocal same, kls, n
        ref, cand = (guide(x.float(), b, cfg_scale).log_softmax(-1) for x in logits)
        same += int((ref.argmax(-1) == cand.argmax(-1)).sum())
        kls += float((ref.exp() * (ref - cand)).sum(-1).sum())
        n += b
        code = ref.argmax(-1)
        return torch.cat([code, code]) if guided else code

    for _ in range(packets):
        codes = [compare([m.semantic_head(h) for m, h in zip(models, hs, strict=True)])]
        dcaches = [m.code_predictor.new_cache(rows) for m in models]
        logits = [
            m.code_predictor.start(dc, h, codes[0]) for m, dc, h in zip(models, dcaches, hs, strict=True)
        ]
        for level in range(1, c.num_codes):
            codes.append(compare(logits))
            if level < c.num_kinematic:
                logits = [
                    m.code_predictor.step(dc, level, codes[-1]) for m, dc in zip(models, dcaches, strict=True)
                ]
        packet = torch.stack(codes, dim=1)
        hs = [m.temporal.step(cache, packet) for m, cache in zip(models, caches, strict=True)]
    p = same / n
    # the standard error of the agreement as a proportion of n steps (binomial)
    return {
        "top1_agreement": p,
        "top1_agreement_se": (p * (1 - p) / n) ** 0.5,
        "mean_kl": kls / n,
        "steps": n,
    }


__all__ = ["ALL_PRECISIONS", "PRECISIONS", "DynamicInt8Linear", "FastDualAxisLM", "Int8Linear", "PackedLinear", "agreement",
           "bytes_per_packet", "check_precision", "fast_model", "full_range_int8", "precision_of"]  # fmt: skip
