"""Training throughput of the Lite generator on the CPU: packets per second and the share of matmul peak.

One optimisation step as ``semoco-generator fit`` takes it: the teacher-forced
forward of :class:`~semoco_generator.models.DualAxisLM` (Lite, 16 x 1,024
codebooks, 2,048-D text features, random weights), the paper's loss
(:func:`semoco_generator.train.losses.generator_loss`, ``lambda_code`` at its full
0.3), backward, gradient clipping at 1.0 and AdamW (lr 2e-4, wd 0.01, betas
0.9 / 0.95), fp32. Micro-batch: ``--clips`` clips (default 2) of ``--packets``
packets (default 300, the paper's longest training clip) after 64 text
tokens; the first step is a warm-up and is not timed.

The share of the machine: the step's matmul FLOPs (forward x 3 for forward
+ backward) over its time, against the FLOP/s of a large fp32 matmul
(``--matmul`` square, best of 5) measured in the same run on the same
threads. FLOPs are counted per axis rather than as 6 x params x tokens,
because the two axes see different token counts: the temporal blocks run on
``64 + 1 + T`` positions per clip, the depth axis (5 blocks, 1,024 wide) on
16 positions per packet, each position using one of the 15 level heads; the
attention score and value products are added (full ``S x S`` on both axes,
as the kernels compute them); embedding look-ups are free.

Run: ``python -m benchmarks bench_generator_training`` or
``python -m benchmarks.bench_generator_training [--clips 2 --packets 300 --steps 1 --threads 1]``.
"""

from __future__ import annotations

import argparse
import time

TEXT_TOKENS = 64


def step_flops(config, clips: int, packets: int, text_tokens: int = TEXT_TOKENS) -> dict[str, float]:
    """Matmul FLOPs of one training step (forward + backward = 3 x forward), per part."""
    w, d = config.width, config.depth_width
    qkv_o = w * config.heads * config.head_dim * 2 + w * config.kv_heads * config.head_dim * 2
    temporal_block = qkv_o + 3 * w * config.ffn
    dq = config.depth_heads * config.depth_head_dim
    depth_block = (
        d * dq * 2 + d * config.depth_kv_heads * config.depth_head_dim * 2 + 3 * d * config.depth_ffn
    )
    s_t = text_tokens + 1 + packets
    s_d = config.num_codes
    fwd = {
        "temporal_blocks": 2 * config.layers * temporal_block * s_t,
        "temporal_attention": config.layers * 4 * s_t * s_t * config.heads * config.head_dim,
        "text_projection": 2 * config.text_dim * w * text_tokens,
        "semantic_eos_heads": 2 * w * (config.codebook_sizes[0] + 1) * (packets + 1),
        "bridge": 2 * w * d * packets if w != d else 0,
        "depth_blocks": 2 * config.depth_layers * depth_block * s_d * packets,
        "depth_attention": config.depth_layers * 4 * s_d * s_d * dq * packets,
        "level_heads": 2 * config.num_kinematic * d * config.codebook_sizes[1] * packets,
    }
    return {k: 3.0 * v * clips for k, v in fwd.items()}


def matmul_flops_per_s(n: int, repeats: int = 5) -> float:
    import torch

    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(prog="bench_generator_training", description=__doc__.splitlines()[0])
    p.add_argument("--clips", type=int, default=2, help="clips per micro-batch")
    p.add_argument("--packets", type=int, default=300, help="packets per clip (paper: at most 300)")
    p.add_argument("--steps", type=int, default=1, help="timed steps after one warm-up step")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--matmul", type=int, default=2048, help="side of the square fp32 matmul of the peak")
    args = p.parse_args(argv if argv is not None else [])
    import resource

    import torch

    from semoco_generator.models import DualAxisLM, GeneratorConfig
    from semoco_generator.train.losses import GeneratorLossWeights, generator_loss

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    config = GeneratorConfig.lite(codebook_sizes=(1024,) * 16, text_dim=2048)
    model = DualAxisLM(config).train()
    opt = torch.optim.AdamW(model.parameters(), lr=2e-4, weight_decay=0.01, betas=(0.9, 0.95))
    b, t = args.clips, args.packets
    g = torch.Generator().manual_seed(0)
    batch = {
        "codes": torch.randint(0, 1024, (b, t, 16), generator=g),
        "code_mask": torch.ones(b, t, dtype=torch.bool),
        "eos_target": torch.zeros(b, t + 1),
        "eos_mask": torch.ones(b, t + 1, dtype=torch.bool),
        "text": torch.randn(b, TEXT_TOKENS, config.text_dim, generator=g),
        "text_mask": torch.ones(b, TEXT_TOKENS, dtype=torch.bool),
    }
    batch["eos_target"][:, t] = 1.0
    weights = GeneratorLossWeights()
    ramp_end = 10**9  # lambda_code at its full value: a step long after the ramp
    drop = torch.zeros(b, dtype=torch.bool)

    def train_step() -> float:
        out = model(batch["codes"], batch["code_mask"], batch["text"], batch["text_mask"], drop)
        loss = generator_loss(out, batch, ramp_end, weights)["total"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        return float(loss.detach())

    peak = matmul_flops_per_s(args.matmul)
    print(f"Lite ({model.count_parameters() / 1e6:.1f}M trainable), micro-batch {b} clips x {t} packets + "
          f"{TEXT_TOKENS} text tokens, fp32, {args.threads} thread(s)", flush=True)  # fmt: skip
    t0 = time.perf_counter()
    train_step()
    print(f"  warm-up step: {time.perf_counter() - t0:.1f} s", flush=True)
    times = []
    for i in range(args.steps):
        t0 = time.perf_counter()
        loss = train_step()
        times.append(time.perf_counter() - t0)
        print(f"  step {i + 1}: {times[-1]:.1f} s (loss {loss:.3f})", flush=True)
    step_s = min(times)
    parts = step_flops(config, b, t)
    total = sum(parts.values())
    peak_after = matmul_flops_per_s(args.matmul)
    peak = max(peak, peak_after)
    rss_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    res = {
        "clips": b,
        "packets": t,
        "threads": args.threads,
        "step_s": step_s,
        "packets_per_s": b * t / step_s,
        "step_tflop": total / 1e12,
        "achieved_gflop_s": total / step_s / 1e9,
        "matmul_gflop_s": peak / 1e9,
        "share_of_matmul": total / step_s / peak,
        "peak_rss_gb": rss_gb,
        "flops_by_part": {k: v / total for k, v in parts.items()},
    }
    print(f"  step {step_s:.1f} s: {res['packets_per_s']:.1f} packets/s "
          f"({res['packets_per_s'] / 12.5:.2f} s of motion per second)")  # fmt: skip
    print(f"  {res['step_tflop']:.2f} TFLOP per step -> {res['achieved_gflop_s']:.1f} GFLOP/s; "
          f"fp32 matmul {args.matmul}^2: {res['matmul_gflop_s']:.1f} GFLOP/s; "
          f"share {100 * res['share_of_matmul']:.0f}%")  # fmt: skip
    shares = ", ".join(f"{k} {100 * v:.1f}%" for k, v in res["flops_by_part"].items())
    print(f"  FLOPs by part: {shares}")
    print(f"  peak resident memory {rss_gb:.1f} GB")
    return res


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
