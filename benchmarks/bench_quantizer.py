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
held-out batch; the time of a training step (assignment + EMA update +
dead-code replacement), the best after the first, ours and theirs; and the time of
the nearest-code search in eval mode (``--eval-levels`` codebooks, the 15 of
SeMoCo's kinematic RVQ, on ``--eval-vectors`` latents: ours
``ResidualVQ.encode``, what ``semoco-tokenizer cache`` runs, theirs its eval
forward) against its **matmul bound**, the ``--eval-levels`` bare
``[N, D] x [D, K]`` matmuls the search cannot avoid, measured in the same
run. Timings interleave the three and keep the best of ``--repeats`` (the
CPU may be shared). Targets: eval within 1.3x of the bound; our training
step at least 1.5x faster than theirs.
``vector-quantize-pytorch`` is a benchmark-only dependency
(requirements-dev.txt); without it the benchmark says so and returns.

Run: ``python -m benchmarks bench_quantizer`` or
``python -m benchmarks.bench_quantizer [--levels 16 --size 1024 --dim 512 --vectors 2048 --steps 20
--eval-levels 15 --eval-vectors 4096 --threads 2 --repeats 5]``.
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
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--eval-levels", type=int, default=15, help="codebooks of the eval-mode search")
    p.add_argument("--eval-vectors", type=int, default=4096, help="latents of the eval-mode search")
    p.add_argument("--repeats", type=int, default=5, help="timed repeats of the eval search (best kept)")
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

    results: dict = {}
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
                         "ms_per_step": 1e3 * min(times[1:] or times)}  # fmt: skip
    a, b = results["ours"], results["vector_quantize_pytorch"]
    results["ratio"] = {"error": a["error"] / b["error"], "time": a["ms_per_step"] / b["ms_per_step"]}

    # eval-mode nearest-code search on trained codebooks (the first --eval-levels of each)
    x = latent_batches(1, args.eval_vectors, args.dim, args.seed + 1)[0]
    ours_eval = ResidualVQ(args.eval_levels, args.size, args.dim).eval()
    ours_eval.codebooks.load_state_dict({k: v for k, v in ours.codebooks.state_dict().items()
                                         if int(k.split(".")[0]) < args.eval_levels})  # fmt: skip
    torch.manual_seed(args.seed)
    theirs_eval = TheirRVQ(dim=args.dim, num_quantizers=args.eval_levels, codebook_size=args.size,
                           decay=args.decay, kmeans_init=True, kmeans_iters=1, threshold_ema_dead_code=1,
                           rotation_trick=False)  # fmt: skip
    theirs_eval.train()
    with torch.no_grad():
        theirs_eval(train[0][None])  # initialise its codebooks
    theirs_eval.eval()
    books = [ours_eval.codebooks[i].embedding.t().contiguous() for i in range(args.eval_levels)]

    def bound() -> None:
        for e in books:
            torch.mm(x, e)

    def search_ours() -> None:
        ours_eval.encode(x[None])

    def search_theirs() -> None:
        theirs_eval(x[None])

    timed = {"matmul_bound": bound, "ours": search_ours, "vector_quantize_pytorch": search_theirs}
    best = dict.fromkeys(timed, float("inf"))
    with torch.no_grad():
        for f in timed.values():
            f()  # warm-up
        for _ in range(args.repeats):
            for name, f in timed.items():
                t = time.perf_counter()
                f()
                best[name] = min(best[name], time.perf_counter() - t)
    ms = {k: 1e3 * v for k, v in best.items()}
    results["eval_search"] = {
        "ms": ms,
        "ours_over_bound": ms["ours"] / ms["matmul_bound"],
        "theirs_over_bound": ms["vector_quantize_pytorch"] / ms["matmul_bound"],
    }
    results["train_speedup_vs_theirs"] = b["ms_per_step"] / a["ms_per_step"]

    print(f"training: {args.levels} levels x {args.size} codes x {args.dim} dims, decay {args.decay}, "
          f"{args.vectors} latents x {args.steps} steps, {args.threads} thread(s)")  # fmt: skip
    print(f"{'':<26}{'rel. error':>12}{'ms / step':>12}")
    for name in ("ours", "vector_quantize_pytorch"):
        print(f"{name:<26}{results[name]['error']:>12.4f}{results[name]['ms_per_step']:>12.1f}")
    print(f"{'ratio ours / theirs':<26}{results['ratio']['error']:>12.3f}{results['ratio']['time']:>12.3f}"
          f"   (theirs is {results['train_speedup_vs_theirs']:.2f}x slower; target >= 1.5x)")  # fmt: skip
    print(f"eval search: {args.eval_levels} levels x {args.size} codes x {args.dim} dims, "
          f"{args.eval_vectors} latents, best of {args.repeats}")  # fmt: skip
    print(f"{'':<26}{'ms':>12}{'/ bound':>12}")
    for name in ("matmul_bound", "ours", "vector_quantize_pytorch"):
        print(f"{name:<26}{ms[name]:>12.1f}{ms[name] / ms['matmul_bound']:>12.2f}")
    print("target: ours / bound <= 1.3")
    return results


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
