"""The linear layers of the fast CPU sampling path: packed fp32, int8 with int16 activations, and
torch's dynamic int8 (:mod:`semoco_generator.infer.fast` swaps them into a fused model).

Each takes the weight ``[out, in]`` of the ``nn.Linear`` it replaces and maps ``[..., in]`` to
``[..., out]`` fp32; ``weight_bytes`` is what one call streams (``fast.bytes_per_packet`` counts it).
"""

from __future__ import annotations

import functools
import warnings

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from semoco_generator.infer import kernels


class PackedLinear(nn.Module):
    """A bias-free fp32 linear layer whose weight is packed for matrix-vector products
    (:mod:`~semoco_generator.infer.kernels`: blocks of four output rows read as one sequential
    stream, AVX2 fused multiply-adds). Input ``[..., in]`` -> output ``[..., out]`` fp32.

    The same products as ``nn.Linear`` in another summation order (within float rounding); at batch 1-2
    it streams the weights near the memory's bandwidth, where the BLAS matrix-vector product does not.
    """

    def __init__(self, weight: Tensor) -> None:
        super().__init__()
        w = weight.detach().float().contiguous()
        self.out_features, self.in_features = w.shape
        self.register_buffer("packed", kernels.gemv().pack(w), persistent=False)
        self.weight_bytes = w.numel() * 4

    def forward(self, x: Tensor) -> Tensor:
        y = kernels.gemv().linear(x.reshape(-1, self.in_features), self.packed, self.out_features, None)
        return y.view(*x.shape[:-1], self.out_features)

    def extra_repr(self) -> str:
        return f"in_features={self.in_features}, out_features={self.out_features}"


class Int8Linear(nn.Module):
    """A bias-free linear layer with int8 weights (symmetric, one fp32 scale per output row and 64
    inputs) and int16 activations (symmetric, one scale per row per call):
    :mod:`~semoco_generator.infer.kernels`.

    The weights are packed as :class:`PackedLinear`'s (a quarter of its bytes, plus 1/16 for the
    scales); the activations keep 15 bits, where dynamic int8 on AVX2 keeps 7, and the int8 x int16
    products are summed exactly in int32 (``vpmaddwd``), so the only roundings are the weights' and
    the activations' own. Input ``[..., in]`` -> output ``[..., out]`` fp32.
    """

    def __init__(self, weight: Tensor) -> None:
        super().__init__()
        kernel = kernels.gemv()
        group = kernel.INT8_GROUP
        w = weight.detach().float()
        self.out_features, self.in_features = n, k = w.shape
        w = F.pad(w, (0, -k % group)).view(n, -1, group)  # [N, groups, 64], zero inputs past K
        scale = w.abs().amax(dim=2).clamp_min(1e-12) / 127.0  # [N, groups]
        q = (w / scale[..., None]).round().clamp(-127, 127).to(torch.int8).view(n, -1)
        self.register_buffer("packed", kernel.pack(q), persistent=False)
        # the scales in the packed blocks' order: [blocks, groups, 4 rows]
        blocks = self.packed.shape[0]
        scale = F.pad(scale, (0, 0, 0, 4 * blocks - n)).view(blocks, 4, -1).transpose(1, 2).contiguous()
        self.register_buffer("scale", scale, persistent=False)
        #: bytes one call streams: the int8 matrix and its scales
        self.weight_bytes = n * k + 4 * n * scale.shape[1]

    def forward(self, x: Tensor) -> Tensor:
        flat = x.reshape(-1, self.in_features).float()
        y = kernels.gemv().linear(flat, self.packed, self.out_features, self.scale)
        return y.view(*x.shape[:-1], self.out_features)

    def extra_repr(self) -> str:
        return f"in_features={self.in_features}, out_features={self.out_features}"


@functools.cache
def full_range_int8() -> bool:
    """Whether the quantised engine's dynamic int8 linear takes 8-bit activations without saturating.

    AVX2's u8 x s8 kernels add products pairwise into 16 bits: 255 x -127 twice is below -32,768, so
    full-range activations against full-range weights can saturate, which is why torch quantises
    activations to 7 bits (``reduce_range``) by default; VNNI dot products sum into 32 bits. The probe
    is that worst case: ``ones [2, 64]`` (quantised to 255) against ``-ones`` weights (-127) is -64 exactly,
    or about half that where the sums saturate.
    """
    weight = -torch.ones(8, 64)
    with warnings.catch_warnings():  # torch.ao's quantised tensors warn of their own deprecation
        warnings.simplefilter("ignore")
        q = torch.quantize_per_channel(weight, torch.full((8,), 1 / 127, dtype=torch.float64),
                                       torch.zeros(8, dtype=torch.long), 0, torch.qint8)  # fmt: skip
    packed = torch.ops.quantized.linear_prepack(q, None)
    y = torch.ops.quantized.linear_dynamic(torch.ones(2, 64), packed, False)
    return bool((y + 64.0).abs().max() < 0.5)


class DynamicInt8Linear(nn.Module):
    """A bias-free linear layer with int8 weights (symmetric, one scale per output row) and activations
    quantised per call (asymmetric uint8, one scale per call): torch's ``quantized::linear_dynamic``.

    ``reduce_range`` (7-bit activations) unless :func:`full_range_int8` says the kernel takes 8 bits.
    Input ``[..., in]`` -> output ``[..., out]`` fp32.
    """

    def __init__(self, weight: Tensor) -> None:
        super().__init__()
        w = weight.detach().float()
        self.out_features, self.in_features = w.shape
        scale = w.abs().amax(dim=1).clamp_min(1e-12) / 127.0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            q = torch.quantize_per_channel(w, scale.double(), torch.zeros(w.shape[0], dtype=torch.long), 0,
                                           torch.qint8)  # fmt: skip
        self._packed = torch.ops.quantized.linear_prepack(q, None)
        self.reduce_range = not full_range_int8()
        #: bytes the kernel streams per call: the int8 matrix and its per-row scales and zero points
        self.weight_bytes = q.numel() + 8 * self.out_features

    def forward(self, x: Tensor) -> Tensor:
        return torch.ops.quantized.linear_dynamic(x, self._packed, self.reduce_range)

    def extra_repr(self) -> str:
        return f"in_features={self.in_features}, out_features={self.out_features}, reduce_range={self.reduce_range}"


__all__ = ["DynamicInt8Linear", "Int8Linear", "PackedLinear", "full_range_int8"]
