"""SeMoCo's quantizers (paper Sec. 3.2, eqs. semantic-quantization, kinematic-rvq, split-quantization).

Four pieces, each on top of the previous one:

* :class:`EMACodebook`: one codebook trained by exponential moving averages
  of assignment counts and sums (no codebook gradient), initialised from the
  first training batch and with dead codes replaced from the batch. All EMA
  state is in registered buffers, so a checkpoint resumes it exactly, and it
  is all-reduced across data-parallel ranks.
* :class:`ResidualVQ`: L codebooks, each quantizing what the previous ones
  left (eq. kinematic-rvq), with per-sample quantizer dropout.
* :class:`SplitQuantizer`: the paper's SeMoCo: a semantic VQ and a 15-level
  kinematic RVQ in parallel on the same latent, each behind its own
  bias-free projections (eqs. semoco-projections, split-quantization).
* :class:`SingleChainQuantizer`: the ablation: one 16-level RVQ on the latent.

Straight-through (reference.md, "Pitfalls"): every quantization path gets
ONE straight-through step, on its summed output, written ``q + (x - sg(x))``
(bit-exactly ``q`` in value, identity in gradient w.r.t. ``x``). A per-level
estimator would hand the encoder (number of active levels) x identity.

* Single chain: ``x`` is the latent, so d(decoder input)/d(latent) = I.
* Split, ``straight_through="code"`` (default): the step is taken in each
  branch's code space, on the semantic code and on the sum of the active
  kinematic levels, and the output projections act on the results:
  ``P_sem_out(e_sem + s - sg(s)) + P_kin_out(sum_l e_l + k - sg(k))``. Each
  branch passes exactly the identity in code space, so
  d(decoder input)/d(latent) = P_sem_out P_sem_in + P_kin_out P_kin_in: the
  Jacobian of the same network with the quantizers removed, and I (up to
  rounding) at initialisation (orthogonal P_in, P_out = P_in^T / 2, see
  :meth:`SplitQuantizer.reset_projections`). All four projections get the
  reconstruction gradient; the input projections also get the commitment
  terms ``||s - sg(e_sem)||^2`` and ``||k - sg(prefix_l)||^2``, the usual
  L_VQ of both branches (eq. reconstruction-objective).
* Split, ``straight_through="latent"``: the step is taken on the latent,
  ``z_q + h - sg(h)`` with ``z_q`` the projected sum of constant codes, so
  d(decoder input)/d(latent) = I exactly at every step. The output
  projections then see no reconstruction gradient; they are trained by an
  alignment term ``||h - z_q||^2`` (the VQ-VAE codebook loss with P_out as
  the codebook's last layer, which also commits the encoder to z_q). On a
  tiny CPU run (16-entry codebooks, 100 AdamW steps on 24 windows) this
  variant let the latent run away (mean h^2 1.1 at step 25, 6.1 at step
  100; "code": 1.4 and 2.5) with ``||h - z_q||^2`` at 70 % of it, and ended
  with a 35 % higher joint error (0.111 m against 0.082 m), which is why
  "code" is the default.

The semantic branch's output for the head G is ``P_sem_out(e_sem + s -
sg(s))`` in both modes, so the semantic loss (eq. semantic-alignment) shapes
P_sem_in, P_sem_out and the encoder.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import Tensor, nn

from semoco_tokenizer.models.config import CodecConfig


def _distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def _masked_mean(values: Tensor, valid: Tensor | None) -> Tensor:
    """Mean of ``values [B, T]`` over the positions where ``valid [B, T]`` is true."""
    if valid is None:
        return values.mean()
    w = valid.to(values.dtype)
    return (values * w).sum() / w.sum().clamp_min(1.0)


def _masked_mse(a: Tensor, b: Tensor, valid: Tensor | None) -> Tensor:
    """Mean squared error of ``[B, T, D]`` tensors over the valid packets."""
    return _masked_mean((a - b).pow(2).mean(-1), valid)


def column_name(column: int) -> str:
    """Metric name of packet column ``column`` (``c00`` is the semantic code)."""
    return f"c{column:02d}"


# --- one codebook ------------------------------------------------------------------


class EMACodebook(nn.Module):
    """A codebook of ``size`` vectors of width ``dim`` trained by EMA (no gradients).

    Buffers (all in the state dict): ``embedding [K, D]``, ``cluster_size [K]``
    (EMA assignment count), ``embed_sum [K, D]`` (EMA sum of assigned vectors)
    and ``initialised`` (bool scalar). ``embedding`` is always
    ``embed_sum / cluster_size`` (Laplace-smoothed), so resuming from the
    buffers continues training exactly.

    In training mode, :meth:`forward` (1) initialises the codebook from the
    batch on the first call, (2) assigns codes with the codebook as it was
    before this batch, (3) all-reduces counts and sums over data-parallel
    ranks and applies the EMA step, and (4) replaces dead codes.
    Initialisation and replacement draw random latents of the batch on every
    rank and broadcast rank 0's draw, so all ranks hold the same codebook.

    Initialisation is a random sample of the batch's latents (with
    replacement when the batch has fewer latents than codes; duplicates win
    no assignments and are replaced as dead codes on the next step). A
    k-means++ seeding was not used: the dead-code rule already moves unused
    codes onto the data within a few steps.
    """

    embedding: Tensor
    cluster_size: Tensor
    embed_sum: Tensor
    initialised: Tensor

    def __init__(
        self,
        size: int,
        dim: int,
        decay: float = 0.99,
        dead_code_threshold: float = 1.0,
        eps: float = 1e-5,
    ) -> None:
        super().__init__()
        self.size = size
        self.dim = dim
        self.decay = decay
        self.dead_code_threshold = dead_code_threshold
        self.eps = eps
        # A fresh code (initial or replacement) starts with this EMA count: at the threshold, so
        # it survives the step it was made in and is replaced after the first step it wins nothing.
        self.fresh_count = max(float(dead_code_threshold), 1.0)
        self.register_buffer("embedding", torch.zeros(size, dim))
        self.register_buffer("cluster_size", torch.zeros(size))
        self.register_buffer("embed_sum", torch.zeros(size, dim))
        self.register_buffer("initialised", torch.zeros((), dtype=torch.bool))

    def extra_repr(self) -> str:
        return f"size={self.size}, dim={self.dim}, decay={self.decay}, dead_code_threshold={self.dead_code_threshold}"

    # --- inference -------------------------------------------------------------------

    def half_norms(self) -> Tensor:
        """``||e_k||^2 / 2`` of every code, ``[K]`` float32, cached until the codebook changes.

        The cache is keyed on the embedding buffer's identity and its version
        counter, which every in-place write bumps (EMA step, dead-code
        replacement, ``load_state_dict``'s copy, ``fill_``); ``.to()`` makes a
        new buffer. So no update path has to remember to invalidate it.
        """
        e = self.embedding
        key = (e.data_ptr(), e._version, e.device, e.dtype)
        cached = getattr(self, "_half_norms", None)
        if cached is None or cached[0] != key:
            with torch.no_grad():
                cached = (key, 0.5 * e.float().pow(2).sum(-1))
            self._half_norms = cached
        return cached[1]

    def quantize(self, x: Tensor) -> Tensor:
        """Nearest code (squared Euclidean) of each vector: ``[..., D] -> [...]`` long.

        ``argmin_k ||x - e_k||^2 = argmin_k (||e_k||^2 / 2 - x . e_k)``: ``||x||^2``
        is the same for every k, so the search is one ``addmm`` of the cached
        half norms and ``-x E^T`` followed by one pass over the ``[N, K]``
        scores (benchmarks/bench_quantizer.py: within 1.3x of the bare matmul).
        ``min(-1).indices`` is ``argmin(-1)`` (both the first minimum) but, in
        torch 2.13 on the CPU, several times faster for ``[4096, 1024]``.
        """
        flat = x.detach().float().reshape(-1, self.dim)
        scores = torch.addmm(self.half_norms()[None], flat, self.embedding.float().t(), alpha=-1.0)
        return scores.min(-1).indices.reshape(x.shape[:-1])

    def lookup(self, codes: Tensor) -> Tensor:
        """Code vectors ``[...] -> [..., D]`` (float32, constant: the codebook gets no gradient)."""
        return F.embedding(codes, self.embedding.float())

    # --- training --------------------------------------------------------------------

    def forward(self, x: Tensor, valid: Tensor | None = None) -> tuple[Tensor, Tensor, dict[str, Tensor]]:
        """Quantize ``x [..., D]``; in training mode also update the codebook from it.

        Args:
            x: vectors to quantize, ``[..., D]``.
            valid: ``[...]`` bool; only valid vectors update the codebook.

        Returns:
            ``(codes [...] long, quantized [..., D] float32, metrics)``. Codes and
            vectors come from the codebook as it was before this update.
        """
        flat = x.detach().float().reshape(-1, self.dim)
        flat_valid = flat if valid is None else flat[valid.reshape(-1)]
        if self.training and not bool(self.initialised):
            self._initialise(flat_valid)
        codes = self.quantize(flat)
        quantized = self.lookup(codes)
        metrics: dict[str, Tensor] = {}
        if self.training:
            valid_codes = codes if valid is None else codes[valid.reshape(-1)]
            metrics = self._update(flat_valid, valid_codes)
        return codes.reshape(x.shape[:-1]), quantized.reshape(*x.shape[:-1], self.dim), metrics

    @torch.no_grad()
    def _shared_sample(self, x: Tensor, n: int) -> Tensor | None:
        """``n`` random rows of ``x [N, D]``, rank 0's draw on every rank; None if rank 0 has no rows."""
        if x.shape[0] > 0:
            idx = (
                torch.randperm(x.shape[0], device=x.device)[:n]
                if x.shape[0] >= n
                else torch.randint(0, x.shape[0], (n,), device=x.device)
            )
            sample, ok = x[idx], 1.0
        else:
            sample, ok = torch.zeros(n, self.dim, device=x.device), 0.0
        # the flag travels with the sample so that every rank takes the same branch below
        packed = torch.cat([sample, torch.full((n, 1), ok, device=x.device)], dim=1)
        if _distributed():
            dist.broadcast(packed, src=0)
        return packed[:, :-1] if bool(packed[0, -1] > 0) else None

    @torch.no_grad()
    def _initialise(self, x: Tensor) -> None:
        sample = self._shared_sample(x, self.size)
        if sample is None:
            return
        self.embedding.copy_(sample)
        self.cluster_size.fill_(self.fresh_count)
        self.embed_sum.copy_(sample * self.fresh_count)
        self.initialised.fill_(True)

    @torch.no_grad()
    def _update(self, x: Tensor, codes: Tensor) -> dict[str, Tensor]:
        """EMA step from valid vectors ``x [N, D]`` and their ``codes [N]``; returns metrics."""
        counts = torch.bincount(codes, minlength=self.size).float()
        sums = torch.zeros(self.size, self.dim, device=x.device).index_add_(0, codes, x)
        stats = torch.cat([counts[:, None], sums], dim=1)
        if _distributed():
            # one collective for counts and sums; every rank then applies the same EMA step
            dist.all_reduce(stats)
        counts, sums = stats[:, 0], stats[:, 1:]
        total = counts.sum()
        if not bool(total > 0):
            return {}
        self.cluster_size.mul_(self.decay).add_(counts, alpha=1.0 - self.decay)
        self.embed_sum.mul_(self.decay).add_(sums, alpha=1.0 - self.decay)
        self._refresh_embedding()
        probs = counts / total
        perplexity = torch.exp(-(probs * torch.log(probs.clamp_min(1e-10))).sum())
        replaced = self._replace_dead_codes(x)
        return {"perplexity": perplexity, "dead_codes": replaced}

    def _refresh_embedding(self) -> None:
        n = self.cluster_size.sum()
        # Laplace smoothing keeps a code with a vanishing count finite until it is replaced
        smoothed = (self.cluster_size + self.eps) / (n + self.size * self.eps) * n
        self.embedding.copy_(self.embed_sum / smoothed[:, None])

    @torch.no_grad()
    def _replace_dead_codes(self, x: Tensor) -> Tensor:
        """Move codes whose EMA count is below the threshold onto random batch vectors."""
        dead = self.cluster_size < self.dead_code_threshold
        n_dead = int(dead.sum())  # the same on all ranks: cluster_size is all-reduced
        if n_dead == 0:
            return torch.zeros((), device=x.device)
        sample = self._shared_sample(x, n_dead)
        if sample is None:
            return torch.zeros((), device=x.device)
        self.embedding[dead] = sample
        self.embed_sum[dead] = sample * self.fresh_count
        self.cluster_size[dead] = self.fresh_count
        return torch.tensor(float(n_dead), device=x.device)


# --- residual VQ --------------------------------------------------------------------


class RVQOutput(NamedTuple):
    """Result of :class:`ResidualVQ`.

    Attributes:
        quantized: ``[B, T, D]`` sum of the code vectors of the active levels
            (constant: no straight-through here, the caller applies one step).
        codes: ``[B, T, L]`` long, all levels (dropout does not change codes).
        active: ``[B]`` long, levels each sample's ``quantized`` sums.
        commitment: scalar, mean over levels of ``||x - sg(prefix_l)||^2``.
        metrics: per-level detached scalars.
    """

    quantized: Tensor
    codes: Tensor
    active: Tensor
    commitment: Tensor
    metrics: dict[str, Tensor]


class ResidualVQ(nn.Module):
    """``levels`` EMA codebooks applied to successive residuals (eq. kinematic-rvq).

    Quantizer dropout (training only): with probability ``dropout`` a
    sample's output sums only the first n levels, n uniform in
    ``[min_levels, levels - 1]``, so the decoder learns to reconstruct from
    every prefix. Codes and codebook updates still cover all levels: a
    deeper level's residual does not depend on whether it reaches the decoder.

    ``first_column`` offsets the metric names (the split quantizer's
    kinematic levels are packet columns 1..15).
    """

    def __init__(
        self,
        levels: int,
        size: int,
        dim: int,
        decay: float = 0.99,
        dead_code_threshold: float = 1.0,
        dropout: float = 0.0,
        min_levels: int = 1,
        first_column: int = 0,
    ) -> None:
        super().__init__()
        if not 1 <= min_levels <= levels:
            raise ValueError(f"min_levels {min_levels} must be in [1, {levels}]")
        self.levels = levels
        self.dim = dim
        self.dropout = dropout
        self.min_levels = min_levels
        self.first_column = first_column
        self.codebooks = nn.ModuleList(
            EMACodebook(size, dim, decay, dead_code_threshold) for _ in range(levels)
        )

    def draw_active_levels(self, batch: int, device: torch.device | str) -> Tensor:
        """Levels used per sample ``[B]``: all in eval mode, randomly truncated in training."""
        full = torch.full((batch,), self.levels, dtype=torch.long, device=device)
        if not self.training or self.dropout <= 0 or self.min_levels >= self.levels:
            return full
        drop = torch.rand(batch, device=device) < self.dropout
        # n < levels, so that a dropped sample is always truncated (the 0.2 of the paper is the real rate)
        short = torch.randint(self.min_levels, self.levels, (batch,), device=device)
        return torch.where(drop, short, full)

    def forward(self, x: Tensor, valid: Tensor | None = None) -> RVQOutput:
        """Quantize ``x [B, T, D]``; ``valid [B, T]`` marks packets that update the codebooks."""
        if x.ndim != 3 or x.shape[-1] != self.dim:
            raise ValueError(f"ResidualVQ input of shape {tuple(x.shape)}; expected [B, T, {self.dim}]")
        x = x.float()
        active = self.draw_active_levels(x.shape[0], x.device)
        residual = x.detach()
        prefix = torch.zeros_like(residual)
        prefix_total = torch.zeros_like(residual)
        quantized = torch.zeros_like(residual)
        codes, level_errors = [], []
        metrics: dict[str, Tensor] = {}
        for level, codebook in enumerate(self.codebooks):
            c, q, m = codebook(residual, valid)
            residual = residual - q
            prefix = prefix + q
            prefix_total = prefix_total + prefix
            quantized = quantized + q * (level < active).to(q.dtype)[:, None, None]
            codes.append(c)
            err = _masked_mean(residual.pow(2).mean(-1), valid)  # = ||x - prefix_l||^2
            level_errors.append(err)
            name = column_name(self.first_column + level)
            metrics[f"residual_mse/{name}"] = err
            metrics.update({f"{k}/{name}": v for k, v in m.items()})
        # mean_l ||x - P_l||^2 = ||x - mean_l P_l||^2 + (a term constant in x): the first part
        # carries the exact gradient of the per-level commitment with one activation instead of L.
        mean_prefix = prefix_total / self.levels
        grad_part = _masked_mse(x, mean_prefix, valid)
        value = torch.stack(level_errors).mean()
        commitment = grad_part + (value - grad_part).detach()
        return RVQOutput(quantized, torch.stack(codes, dim=-1), active, commitment, metrics)

    def encode(self, x: Tensor) -> Tensor:
        """Codes ``[B, T, L]`` of ``x [B, T, D]`` (no update, no dropout)."""
        residual = x.detach().float()
        codes = []
        for codebook in self.codebooks:
            c = codebook.quantize(residual)
            residual = residual - codebook.lookup(c)
            codes.append(c)
        return torch.stack(codes, dim=-1)

    def decode(self, codes: Tensor) -> Tensor:
        """Sum of the code vectors of the first ``n`` levels, ``[B, T, n] -> [B, T, D]`` (n may be 0)."""
        n = codes.shape[-1]
        if n > self.levels:
            raise ValueError(f"{n} levels of codes for a {self.levels}-level RVQ")
        out = torch.zeros(*codes.shape[:-1], self.dim, device=codes.device)
        for level in range(n):
            out = out + self.codebooks[level].lookup(codes[..., level])
        return out


# --- packet quantizers ----------------------------------------------------------------


class QuantizerOutput(NamedTuple):
    """Result of a packet quantizer.

    Attributes:
        quantized: ``[B, T, D]`` decoder input; d(quantized)/d(latent) = identity.
        codes: ``[B, T, 16]`` long; column 0 is the semantic code.
        semantic: ``[B, T, D]`` quantized semantic embeddings for the head G.
        commitment: scalar L_VQ (before its weight).
        active_levels: ``[B]`` long, kinematic levels in each sample's ``quantized``.
        metrics: detached scalars (per-column perplexity, residual error, dead codes).
    """

    quantized: Tensor
    codes: Tensor
    semantic: Tensor
    commitment: Tensor
    active_levels: Tensor
    metrics: dict[str, Tensor]


def _straight_through(latent: Tensor, quantized: Tensor) -> Tensor:
    """``quantized`` in value, identity in gradient w.r.t. ``latent``.

    Written ``q + (x - sg(x))`` rather than ``x + sg(q - x)``: the value is
    then bit-exactly ``q``, equal to what ``decode`` computes from the codes.
    ``q`` itself is a sum of codebook vectors, which carry no gradient.
    """
    return quantized + (latent - latent.detach())


class SplitQuantizer(nn.Module):
    """Semantic VQ + kinematic RVQ in parallel on one latent (eqs. semoco-projections, split-quantization).

    Both branches read the full latent through their own bias-free
    ``latent -> code`` projections; their quantized outputs pass bias-free
    ``code -> latent`` projections and are summed. Packet columns:
    ``[q_sem, q_kin1 .. q_kinL]`` (eq. motion-packet). Quantizer dropout acts
    on the kinematic levels only and keeps at least one of them.
    """

    def __init__(self, config: CodecConfig) -> None:
        super().__init__()
        c = config
        self.latent_dim = c.latent_dim
        self.straight_through = c.straight_through
        self.sem_in = nn.Linear(c.latent_dim, c.code_dim, bias=False)
        self.kin_in = nn.Linear(c.latent_dim, c.code_dim, bias=False)
        self.sem_out = nn.Linear(c.code_dim, c.latent_dim, bias=False)
        self.kin_out = nn.Linear(c.code_dim, c.latent_dim, bias=False)
        self.semantic = EMACodebook(c.codebook_size, c.code_dim, c.ema_decay, c.dead_code_threshold)
        self.kinematic = ResidualVQ(c.kinematic_levels, c.codebook_size, c.code_dim, c.ema_decay,
                                    c.dead_code_threshold, dropout=c.quantizer_dropout, min_levels=1,
                                    first_column=1)  # fmt: skip
        self.reset_projections()

    @torch.no_grad()
    def reset_projections(self) -> None:
        """Orthogonal input projections and output projections 0.5 x their transposes.

        Then P_sem_out P_sem_in + P_kin_out P_kin_in = I (for code_dim >=
        latent_dim): the quantizer starts as a gradient identity and, with
        fine enough codes, as a value identity, so the encoder and decoder
        start from a working auto-encoder instead of a random linear map.
        """
        for p_in, p_out in ((self.sem_in, self.sem_out), (self.kin_in, self.kin_out)):
            nn.init.orthogonal_(p_in.weight)
            p_out.weight.copy_(0.5 * p_in.weight.t())

    def forward(self, h: Tensor, valid: Tensor | None = None) -> QuantizerOutput:
        """Quantize latents ``h [B, T, D]``; ``valid [B, T]`` marks real packets."""
        with torch.autocast(device_type=h.device.type, enabled=False):
            # code assignment and EMA statistics in float32 even under bf16 autocast
            h = h.float()
            s, k = self.sem_in(h), self.kin_in(h)
            sem_codes, e_sem, sem_metrics = self.semantic(s, valid)
            kin = self.kinematic(k, valid)
            # one straight-through step per branch, on its summed output ("Pitfalls"): d/ds = I, and
            # d/dk = I however many kinematic levels are active
            sem_st = _straight_through(s, e_sem)
            semantic = self.sem_out(sem_st)
            commit_sem = _masked_mse(s, e_sem, valid)
            commitment = commit_sem + kin.commitment
            extra: dict[str, Tensor] = {}
            if self.straight_through == "code":
                quantized = semantic + self.kin_out(_straight_through(k, kin.quantized))
            else:
                z_q = self.sem_out(e_sem) + self.kin_out(kin.quantized)
                align = _masked_mse(h, z_q, valid)
                quantized = _straight_through(h, z_q.detach())
                commitment = commitment + align
                extra["commitment/align"] = align.detach()
        metrics = {f"{k_}/c00": v for k_, v in sem_metrics.items()}
        metrics.update(kin.metrics)
        metrics.update({"commitment/semantic": commit_sem.detach(), "commitment/kinematic":
                        kin.commitment.detach(), "active_levels": kin.active.float().mean(), **extra})  # fmt: skip
        codes = torch.cat([sem_codes[..., None], kin.codes], dim=-1)
        return QuantizerOutput(quantized, codes, semantic, commitment, kin.active, metrics)

    def encode(self, h: Tensor) -> Tensor:
        """Packet codes ``[B, T, 1 + L]`` of latents ``h [B, T, D]`` (no update)."""
        with torch.autocast(device_type=h.device.type, enabled=False):
            h = h.float()
            sem = self.semantic.quantize(self.sem_in(h))
            return torch.cat([sem[..., None], self.kinematic.encode(self.kin_in(h))], dim=-1)

    def decode(self, codes: Tensor) -> Tensor:
        """Decoder input ``[B, T, D]`` from ``codes [B, T, 1 + k]``: semantic + first k kinematic levels."""
        if codes.shape[-1] < 1:
            raise ValueError("a packet prefix needs at least the semantic code")
        with torch.autocast(device_type=codes.device.type, enabled=False):
            z_sem = self.sem_out(self.semantic.lookup(codes[..., 0]))
            return z_sem + self.kin_out(self.kinematic.decode(codes[..., 1:]))


class SingleChainQuantizer(nn.Module):
    """One RVQ of ``1 + kinematic_levels`` levels on the latent itself (the paper's single-chain ablation).

    Level 0 is packet column 0; the semantic head reads the quantized sum of
    ``semantic_levels`` (level 0, or levels 0-1). Dropout keeps level 0 and
    at least one more level, mirroring the split quantizer's "semantic code
    plus at least one kinematic level".
    """

    def __init__(self, config: CodecConfig) -> None:
        super().__init__()
        c = config
        self.semantic_levels = len(c.semantic_levels)
        self.chain = ResidualVQ(c.num_codes, c.codebook_size, c.code_dim, c.ema_decay,
                                c.dead_code_threshold, dropout=c.quantizer_dropout,
                                min_levels=max(2, self.semantic_levels))  # fmt: skip

    def forward(self, h: Tensor, valid: Tensor | None = None) -> QuantizerOutput:
        """Quantize latents ``h [B, T, D]``; ``valid [B, T]`` marks real packets."""
        with torch.autocast(device_type=h.device.type, enabled=False):
            h = h.float()
            out = self.chain(h, valid)
            quantized = _straight_through(h, out.quantized)
            # the head reads a prefix of the chain, passed straight through to the latent
            semantic = _straight_through(h, self.chain.decode(out.codes[..., : self.semantic_levels]))
        metrics = dict(out.metrics)
        metrics.update({"commitment/chain": out.commitment.detach(),
                        "active_levels": (out.active - 1).float().mean()})  # fmt: skip
        return QuantizerOutput(quantized, out.codes, semantic, out.commitment, out.active - 1, metrics)

    def encode(self, h: Tensor) -> Tensor:
        """Packet codes ``[B, T, 1 + L]`` of latents ``h [B, T, D]`` (no update)."""
        with torch.autocast(device_type=h.device.type, enabled=False):
            return self.chain.encode(h.float())

    def decode(self, codes: Tensor) -> Tensor:
        """Decoder input ``[B, T, D]`` from the first ``1 + k`` levels ``codes [B, T, 1 + k]``."""
        if codes.shape[-1] < 1:
            raise ValueError("a packet prefix needs at least one code")
        with torch.autocast(device_type=codes.device.type, enabled=False):
            return self.chain.decode(codes)


def build_quantizer(config: CodecConfig) -> SplitQuantizer | SingleChainQuantizer:
    """The packet quantizer named by ``config.quantizer``."""
    if config.quantizer == "split":
        return SplitQuantizer(config)
    return SingleChainQuantizer(config)
