"""Our residual quantizer against ``vector_quantize_pytorch.ResidualVQ``: error and time per step.

Both quantizers get the same configuration (levels, codebook size, code
width, EMA decay 0.99, dead-code threshold 1, codebooks initialised from
the first batch: ours from a random sample of it; theirs with
``kmeans_init=True, kmeans_iters=1``, a random sample refined by one k-means
iteration, the nearest setting the library has (``kmeans_iters=0`` fails in
it), which favours theirs slightly) and the same latents: every training step
draws a fresh batch from one fixed distribution (a mixture of Gaussians in
a 64-D subspace of the code space, plus isotropic noise), identical for both.
After the training steps, both quantize one held-out batch in eval mode.

Early on the comparison measures the initialisations (theirs starts from
one k-means iteration); run enough steps for both to converge when
comparing the EMA training itself (e.g. ``--size 256 --dim 128 --steps 300``).

Reported: relative quantization error ``||x - q||^2 / ||x||^2`` of the
held-out batch, mean time of a training step (assignment + EMA update +
dead-code replacement) after the first, and ours / theirs ratios.
``vector-quantize-pytorch`` is a benchmark-only dependency
(requirements-dev.txt); without it the benchmark says so and returns.

Run: ``python -m benchmarks bench_quantizer`` or
``python -m benchmarks.bench_quantizer [--levels 16 --size 1024 --dim 512 --vectors 2048 --steps 20]``.
"""

from __future__ import annotations

import argparse
import time


def latent_batches(n_batches: int, vectors: int, dim: int, seed: int = 0):
    """``n_batches`` batches ``[vectors, dim]`` from one fixed mixture distribution."""
    import torch

    g = torch.Generator().manual_seed(seed)
    sub = min(64, dim)
    basis = torch.linalg.qr(torch.randn(dim, sub, generator=g))[0]  # [dim, sub], orthonormal columns
    centres = 3.0 * torch.randn(256, sub, generator=g)
    scales = 0.3 + torch.rand(256, 1, generator=g)
    out = []
    for _ in range(n_batches):
        k = torch.randint(0, 256, (vectors,), generator=g)
        z = centres[k] + scales[k] * torch.randn(vectors, sub, generator=g)
        out.append(z @ basis.T + 0.05 * torch.randn(vectors, dim, generator=g))
    return out


def _relative_error(x, q) -> float:
    return float((x - q).pow(2).sum() / x.pow(2).sum())


def main(argv: list[str] | None = None) -> dict | None:
    p = argparse.ArgumentParser(prog="bench_quantizer", description=__doc__.splitlines()[0])
    p.add_argument("--levels", type=int, default=16)
    p.add_argument("--size", type=int, default=1024, help="entries per codebook")
    p.add_argument("--dim", type=int, default=512)
    p.add_argument("--vectors", type=int, default=2048, help="latents per training step")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--decay", type=float, default=0.99)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv if argv is not None else [])
    try:
        from loguru import logger  # theirs logs a deprecation warning per level; the setting is deliberate
        from vector_quantize_pytorch import ResidualVQ as TheirRVQ

        logger.disable("vector_quantize_pytorch")
    except ImportError:
        print("bench_quantizer: skipped: vector-quantize-pytorch is not installed "
              "(pip install -r requirements-dev.txt; it is a benchmark-only dependency)")  # fmt: skip
        return None
    import torch

    from semoco_tokenizer.models import ResidualVQ

    torch.set_num_threads(args.threads)
    batches = latent_batches(args.steps + 1, args.vectors, args.dim, args.seed)
    train, held_out = batches[:-1], batches[-1]

    torch.manual_seed(args.seed)
    ours = ResidualVQ(
        args.levels, args.size, args.dim, decay=args.decay, dead_code_threshold=1.0, dropout=0.0
    )
    torch.manual_seed(args.seed)
    theirs = TheirRVQ(dim=args.dim, num_quantizers=args.levels, codebook_size=args.size, decay=args.decay,
                      kmeans_init=True, kmeans_iters=1, threshold_ema_dead_code=1, rotation_trick=False)  # fmt: skip

    def step_ours(x):
        return ours(x[None]).quantized[0]

    def step_theirs(x):
        return theirs(x[None])[0][0]

    results = {}
    for name, module, step in (("ours", ours, step_ours), ("vector_quantize_pytorch", theirs, step_theirs)):
        module.train()
        times = []
        with torch.no_grad():
            for x in train:
                t = time.perf_counter()
                step(x)
                times.append(time.perf_counter() - t)
            module.eval()
            q = step(held_out)
        results[name] = {"error": _relative_error(held_out, q),
                         "ms_per_step": 1e3 * sum(times[1:]) / max(1, len(times) - 1)}  # fmt: skip
    a, b = results["ours"], results["vector_quantize_pytorch"]
    results["ratio"] = {"error": a["error"] / b["error"], "time": a["ms_per_step"] / b["ms_per_step"]}
    print(f"{args.levels} levels x {args.size} codes x {args.dim} dims, decay {args.decay}, "
          f"{args.vectors} latents x {args.steps} steps, {args.threads} thread(s)")  # fmt: skip
    print(f"{'':<26}{'rel. error':>12}{'ms / step':>12}")
    for name in ("ours", "vector_quantize_pytorch"):
        print(f"{name:<26}{results[name]['error']:>12.4f}{results[name]['ms_per_step']:>12.1f}")
    print(f"{'ratio ours / theirs':<26}{results['ratio']['error']:>12.3f}{results['ratio']['time']:>12.3f}")
    return results


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
