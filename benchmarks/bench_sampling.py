"""Sampling speed of the dual-axis generator on the CPU: KV cache against recomputation, CFG against none.

For the tiny config (``GeneratorConfig.tiny()``, 64-entry codebooks, 384-D
text) and Lite (``GeneratorConfig.lite()``, 1,024-entry codebooks, 2,048-D
text; random weights), at 125 packets (10 s of motion at 12.5 Hz) after a
64-token caption:

* temporal axis alone: prefill ``[text | BOS]``, then per packet the semantic
  head (greedy q_sem) and one temporal step with a fixed random packet, with
  the KV cache (``TemporalTransformer.step``) or recomputing the whole
  sequence per packet (``TemporalTransformer.forward``, what
  ``use_cache=False`` does), batch 1 and 8;
* end to end: :func:`semoco_generator.infer.sampling.sample_packets` with forced
  length 125, the depth axis included, unguided (CFG 1) and guided (CFG 3,
  conditional + null rows in one batch), batch 1 and 8; cached, and for the
  tiny config also ``use_cache=False``.

Figures: packets per second over the batch (positions per second for the
temporal axis alone) and the real-time factor (packets/s / 12.5: 1.0 means a
second of motion per second). Peer, measured in the same run: transformers'
``GPT2LMHeadModel`` with random weights at Lite's temporal size (12 layers x
768, 12 heads), 64 prompt tokens, 125 new tokens, greedy ``generate`` with
and without ``use_cache``.

Targets (issue 8, PASS/FAIL): Lite's temporal axis with its cache at least 5x
faster than recomputation at 125 packets (batch 1); at least as many
positions per second as the GPT-2 peer with its cache (batch 1; the two timed
alternately, best of each, so that a shared machine's load hits both alike);
CFG at most 1.3x the unguided end-to-end cost at batch 1 (batch 8 reported).
Lite's end-to-end runs default to 25 packets (``--lite-e2e-packets``): its
depth axis, which dominates, costs the same at every packet, and 125 packets
at batch 1 take minutes on one core.

Run: ``python -m benchmarks bench_sampling`` or
``python -m benchmarks.bench_sampling [--threads 2 --packets 125 --skip-lite]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from functools import partial

PACKET_RATE = 12.5
TEXT_TOKENS = 64


def _best(fn: Callable[[], None], repeats: int) -> float:
    """Smallest wall time of ``repeats`` calls (seconds)."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def _inputs(config, rows: int, packets: int, seed: int = 0):
    import torch

    g = torch.Generator().manual_seed(seed)
    text = torch.randn(rows, TEXT_TOKENS, config.text_dim, generator=g)
    mask = torch.ones(rows, TEXT_TOKENS, dtype=torch.bool)
    sizes = torch.tensor(config.codebook_sizes)
    codes = (torch.rand(rows, packets, config.num_codes, generator=g) * sizes).long()
    return text, mask, codes


def temporal_cached(model, text, mask, codes) -> None:
    """Prefill, then per packet: greedy q_sem from the state and one cached temporal step."""
    t_axis = model.temporal
    rows, packets = codes.shape[:2]
    cache = t_axis.new_cache(rows, text.shape[1] + 1 + packets)
    h = t_axis.prefill(cache, rows, text, mask)
    for t in range(packets):
        model.semantic_head(h).argmax(-1)
        h = t_axis.step(cache, codes[:, t])


def temporal_recompute(model, text, mask, codes) -> None:
    """Per packet: the whole ``[text | BOS | packets so far]`` through the temporal axis again."""
    import torch

    rows, packets = codes.shape[:2]
    for t in range(packets + 1):
        valid = torch.ones(rows, t, dtype=torch.bool)
        h = model.temporal(codes[:, :t], valid, text, mask)[:, -1]
        model.semantic_head(h).argmax(-1)


def end_to_end(model, text, mask, packets: int, cfg: float, use_cache: bool) -> None:
    import torch

    from semoco_generator.infer.sampling import SamplingConfig, sample_packets

    settings = SamplingConfig(cfg_scale=cfg, use_cache=use_cache)
    sample_packets(model, text, mask, settings, lengths=[packets] * text.shape[0],
                   generator=torch.Generator().manual_seed(0))  # fmt: skip


def gpt2_peer(packets: int, repeats: int, slow_repeats: int, lite_config=None) -> dict[str, float]:
    """Tokens per second of a random-weight GPT-2 (12 x 768) generating ``packets`` tokens after 64.

    With ``lite_config``, the batch-1 cached figure is measured paired with Lite's cached temporal
    axis (same prompt length and packet count), the two timed alternately ``repeats`` times and the
    best of each kept, so that a shared machine's changing load hits both alike.
    """
    import torch

    try:
        from transformers import GPT2Config, GPT2LMHeadModel
    except ImportError:
        print("bench_sampling: GPT-2 peer skipped: transformers is not installed")
        return {}
    torch.manual_seed(0)
    model = GPT2LMHeadModel(GPT2Config(n_layer=12, n_embd=768, n_head=12, n_positions=1024)).eval()
    prompt = torch.randint(0, model.config.vocab_size, (1, TEXT_TOKENS))

    def run(use_cache: bool, batch: int) -> None:
        ids = prompt.expand(batch, -1)
        model.generate(ids, attention_mask=torch.ones_like(ids), max_new_tokens=packets,
                       min_new_tokens=packets, do_sample=False, use_cache=use_cache,
                       pad_token_id=0)  # fmt: skip

    out = {}
    with torch.no_grad():
        run(True, 1)  # warm-up
        if lite_config is not None:
            from semoco_generator.models import DualAxisLM

            torch.manual_seed(0)
            lite = DualAxisLM(lite_config).eval()
            ours = partial(temporal_cached, lite, *_inputs(lite_config, 1, packets))
            ours()  # warm-up
            best_ours = best_peer = float("inf")
            for _ in range(repeats):
                best_ours = min(best_ours, _best(ours, 1))
                best_peer = min(best_peer, _best(partial(run, True, 1), 1))
            out["paired_lite_temporal_cached_b1"] = packets / best_ours
            out["cached_b1"] = packets / best_peer
            print(f"  [paired] lite temporal {out['paired_lite_temporal_cached_b1']:.1f} packets/s, "
                  f"gpt2 {out['cached_b1']:.1f} tokens/s", flush=True)  # fmt: skip
            del lite
        cases = [("cached_b8", True, 8, 1), ("recompute_b1", False, 1, slow_repeats)]
        if lite_config is None:
            cases.insert(0, ("cached_b1", True, 1, repeats))
        for key, use_cache, batch, times in cases:
            out[key] = batch * packets / _best(partial(run, use_cache, batch), times)
            print(f"  [gpt2] {key}: {out[key]:.1f} tokens/s", flush=True)
    out["cache_ratio_b1"] = out["cached_b1"] / out["recompute_b1"]
    return out


def triad_bandwidth(threads: int, mb: int = 256, repeats: int = 5) -> float:
    """STREAM-style triad ``a = b + s c`` on three fp32 arrays of ``mb`` MB each, ``threads`` intra-op
    threads: GB/s counting 2 arrays read and 1 written (best of ``repeats``)."""
    import torch

    n = mb * 1024 * 1024 // 4
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        a, b, c = torch.empty(n), torch.rand(n), torch.rand(n)
        torch.add(b, c, alpha=3.0, out=a)  # touch every page first
        t = _best(lambda: torch.add(b, c, alpha=3.0, out=a), repeats)
    finally:
        torch.set_num_threads(before)
    return 3 * n * 4 / t / 1e9


def read_bandwidth(threads: int, mb: int = 1024, repeats: int = 5) -> float:
    """Read-only bandwidth: the sum of one fp32 array of ``mb`` MB, ``threads`` intra-op threads (GB/s,
    best of ``repeats``). Reported beside the triad: a matrix-vector product only reads its weights,
    and a machine's read stream and its triad can differ by half."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        x = torch.rand(mb * 1024 * 1024 // 4)
        x.sum()
        t = _best(lambda: x.sum(), repeats)
    finally:
        torch.set_num_threads(before)
    return x.numel() * 4 / t / 1e9


def bench_precisions(config, packets: int, repeats: int, threads: int, agreement_packets: int) -> dict:
    """Lite at batch 1, CFG 3, forced ``packets``: the reference path (``baseline``) and the fast path
    per precision, timed interleaved (``repeats`` rounds, best of each), with the bytes each reads per
    packet, the triad bandwidth measured in the same run and the bound it gives; for bf16 and the int8s the
    top-1 agreement and mean KL against fp32 (a seeded random 2,048-D text stand-in)."""
    import torch

    from semoco_generator.infer.fast import PRECISIONS, agreement, bytes_per_packet, fast_model
    from semoco_generator.models import DualAxisLM

    torch.manual_seed(0)
    reference = DualAxisLM(config).eval()
    models = {"baseline": reference, **{p: fast_model(reference, p) for p in PRECISIONS}}
    text, mask, _ = _inputs(config, 1, 1)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    out: dict = {}
    try:
        with torch.no_grad():
            for m in models.values():  # warm-up (and int8's first-call packing)
                end_to_end(m, text, mask, 2, 3.0, True)
            bandwidth = triad_bandwidth(threads)
            best = dict.fromkeys(models, float("inf"))
            for _ in range(repeats):
                for name, m in models.items():
                    best[name] = min(
                        best[name], _best(partial(end_to_end, m, text, mask, packets, 3.0, True), 1)
                    )
            bandwidth = max(bandwidth, triad_bandwidth(threads))  # before and after the timed runs
            reading = read_bandwidth(threads)
            for name, m in models.items():
                per_module = bytes_per_packet(m)
                total = sum(per_module.values())
                pps = packets / best[name]
                bound = bandwidth * 1e9 / total
                out[name] = {"packets_per_s": pps, "bytes_per_packet": total, "bandwidth_gb_s": bandwidth,
                             "bound_packets_per_s": bound, "ratio_to_bound": pps / bound,
                             "read_bandwidth_gb_s": reading,
                             "ratio_to_read_bound": pps * total / (reading * 1e9),
                             "bytes_per_module": per_module}  # fmt: skip
                print(f"  [lite {name}] {pps:.2f} packets/s, {total / 1e6:.0f} MB/packet, "
                      f"bound {bound:.1f} packets/s at {bandwidth:.1f} GB/s: {pps / bound:.2f}x", flush=True)  # fmt: skip
            for name in ("bf16", "int8", "int8-dynamic"):
                out[name].update(agreement(models["fp32"], models[name], text, mask, agreement_packets))
    finally:
        torch.set_num_threads(before)
    return out


def write_json(results: dict, path: str = "runs/bench/sampling.json") -> None:
    import json
    from pathlib import Path

    from semoco_motion.atomic import atomic_write_text

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(results, indent=2, default=float) + "\n")


def bench_config(
    name: str, config, packets: int, e2e_packets: int, repeats: int, slow_repeats: int, slow: bool
) -> dict:
    """Every case of one config; ``slow`` = this config's recomputation is cheap enough for batch 8 and
    end to end."""
    import torch

    from semoco_generator.models import DualAxisLM

    torch.manual_seed(0)
    model = DualAxisLM(config).eval()
    res: dict[str, float] = {}

    def measure(key: str, fn: Callable[[], None], n: int, times: int) -> None:
        res[key] = n / _best(fn, times)
        print(f"  [{name}] {key}: {res[key]:.1f} packets/s", flush=True)

    with torch.no_grad():
        text, mask, codes = _inputs(config, 1, 4)
        temporal_cached(model, text, mask, codes)  # warm-up
        end_to_end(model, text, mask, 4, 3.0, True)
        for b in (1, 8):
            text, mask, codes = _inputs(config, b, packets)
            measure(
                f"temporal_cached_b{b}",
                partial(temporal_cached, model, text, mask, codes),
                b * packets,
                repeats,
            )
            if b == 1 or slow:
                measure(f"temporal_recompute_b{b}", partial(temporal_recompute, model, text, mask, codes),
                        b * packets, slow_repeats)  # fmt: skip
            for cfg in (1.0, 3.0):
                measure(f"e2e_cached_cfg{cfg:g}_b{b}", partial(end_to_end, model, text, mask, e2e_packets, cfg, True),
                        b * e2e_packets, slow_repeats)  # fmt: skip
            if slow and b == 1:
                measure("e2e_recompute_cfg3_b1", partial(end_to_end, model, text, mask, e2e_packets, 3.0, False),
                        e2e_packets, slow_repeats)  # fmt: skip
    return res


def _row(label: str, pps: float | None) -> str:
    if pps is None:
        return f"  {label:<44}{'-':>12}{'-':>10}"
    return f"  {label:<44}{pps:>12.1f}{pps / PACKET_RATE:>10.2f}"


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(prog="bench_sampling", description=__doc__.splitlines()[0])
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="intra-op threads (1: on a shared machine a second thread waits for a busy core)",
    )
    p.add_argument("--packets", type=int, default=125)
    p.add_argument(
        "--lite-e2e-packets",
        type=int,
        default=25,
        help="packets of Lite's end-to-end runs (its depth axis costs the same at every packet)",
    )
    p.add_argument("--repeats", type=int, default=2, help="repeats of the cached temporal axis (best taken)")
    p.add_argument(
        "--slow-repeats", type=int, default=1, help="repeats of recomputation and of the end-to-end runs"
    )
    p.add_argument("--skip-lite", action="store_true")
    p.add_argument("--precision-threads", type=int, default=2,
                   help="threads of the per-precision Lite runs and of the triad (the issue's two)")  # fmt: skip
    p.add_argument("--precision-packets", type=int, default=25, help="packets of each per-precision Lite run")
    p.add_argument("--precision-repeats", type=int, default=3, help="interleaved rounds (best of each taken)")
    p.add_argument("--agreement-packets", type=int, default=32,
                   help="packets over which bf16 / int8 / int8-dynamic are compared with fp32 (x 16 codes each)")  # fmt: skip
    p.add_argument("--precision-only", action="store_true", help="only the per-precision Lite table")
    p.add_argument("--json", default="runs/bench/sampling.json", help="where the figures are written")
    args = p.parse_args(argv if argv is not None else [])
    import torch

    from semoco_generator.models import GeneratorConfig

    torch.set_num_threads(args.threads)
    n = args.packets
    configs = {"tiny": GeneratorConfig.tiny(codebook_sizes=(64,) * 16, text_dim=384)}
    if not args.skip_lite:
        configs["lite"] = GeneratorConfig.lite(codebook_sizes=(1024,) * 16)
    results: dict = {"threads": args.threads, "packets": n}
    if not args.skip_lite:
        lite = configs["lite"]
        precision = bench_precisions(lite, args.precision_packets, args.precision_repeats, args.precision_threads,
                                     args.agreement_packets)  # fmt: skip
        results["lite"] = dict(precision)
        print_precisions(precision, args)
        write_json(results, args.json)
    if args.precision_only:
        return results
    for name, config in configs.items():
        t = time.perf_counter()
        tiny = name == "tiny"
        results.setdefault(name, {}).update(bench_config(name, config, n, n if tiny else args.lite_e2e_packets,
                                                         args.repeats, args.slow_repeats, tiny))  # fmt: skip
        results[name]["seconds"] = time.perf_counter() - t
    t = time.perf_counter()
    results["gpt2"] = gpt2_peer(n, args.repeats + 1, args.slow_repeats, configs.get("lite"))
    results["gpt2"]["seconds"] = time.perf_counter() - t

    print(f"{n} packets ({n / PACKET_RATE:g} s of motion) after {TEXT_TOKENS} text tokens, "
          f"{args.threads} thread(s); packets/s over the batch, real-time factor = packets/s / {PACKET_RATE}")  # fmt: skip
    print(f"  {'':<44}{'packets/s':>12}{'x real':>10}")
    for name in configs:
        r = results[name]
        e2e_n = n if name == "tiny" else args.lite_e2e_packets
        print(f"{name} ({r['seconds']:.0f} s; end to end at {e2e_n} packets)")
        for b in (1, 8):
            print(_row(f"temporal axis, KV cache, batch {b}", r.get(f"temporal_cached_b{b}")))
            print(_row(f"temporal axis, recompute, batch {b}", r.get(f"temporal_recompute_b{b}")))
            for cfg in (1, 3):
                print(_row(f"end to end, KV cache, CFG {cfg}, batch {b}", r.get(f"e2e_cached_cfg{cfg}_b{b}")))
        if "e2e_recompute_cfg3_b1" in r:
            print(_row("end to end, recompute, CFG 3, batch 1", r["e2e_recompute_cfg3_b1"]))
        print(
            f"  cache / recompute (temporal, batch 1): {r['temporal_cached_b1'] / r['temporal_recompute_b1']:.1f}x"
        )
        for b in (1, 8):
            ratio = r[f"e2e_cached_cfg1_b{b}"] / r[f"e2e_cached_cfg3_b{b}"]
            results[name][f"cfg_cost_b{b}"] = ratio
            print(f"  CFG 3 / CFG 1 cost, batch {b}: {ratio:.2f}x")
    g = results["gpt2"]
    if "cached_b1" in g:
        print(f"GPT-2 peer, random weights, 12 x 768 ({g['seconds']:.0f} s)")
        print(_row("generate, use_cache, batch 1" + (" (paired)" if "paired_lite_temporal_cached_b1" in g else ""),
                   g["cached_b1"]))  # fmt: skip
        print(_row("generate, use_cache, batch 8", g["cached_b8"]))
        print(_row("generate, no cache, batch 1", g["recompute_b1"]))
        print(f"  cache / recompute, batch 1: {g['cache_ratio_b1']:.1f}x")
    if "lite" in results:
        r = results["lite"]
        checks = [("Lite temporal axis: KV cache >= 5x recomputation at 125 packets (batch 1)",
                   r["temporal_cached_b1"] / r["temporal_recompute_b1"], 5.0, ">=")]  # fmt: skip
        if "cached_b1" in g:
            print(_row("Lite temporal axis, KV cache, batch 1 (paired with the peer)",
                       g["paired_lite_temporal_cached_b1"]))  # fmt: skip
            checks.append(("Lite temporal positions/s >= GPT-2 peer with its cache (batch 1, paired runs)",
                           g["paired_lite_temporal_cached_b1"] / g["cached_b1"], 1.0, ">="))  # fmt: skip
        checks.append(("Lite CFG 3 cost <= 1.3x CFG 1 (end to end, batch 1)", r["cfg_cost_b1"], 1.3, "<="))
        results["targets"] = {}
        for label, value, bound, op in checks:
            ok = value >= bound if op == ">=" else value <= bound
            results["targets"][label] = ok
            print(f"{'PASS' if ok else 'FAIL'}  {label}: {value:.2f} ({op} {bound:g})")
        print_precisions({k: r[k] for k in ("baseline", "fp32", "bf16", "int8", "int8-dynamic")}, args)
        results["targets"].update(precision_targets(r))
    write_json(results, args.json)
    return results


def precision_targets(r: dict) -> dict[str, bool]:
    """The fast path's targets (PASS/FAIL): fp32 and int8 at >= 0.7x their bandwidth bound, int8 at
    real time (or, where 0.7x its bound is below 12.5 packets/s, at >= 0.7x the bound), int8 agreeing
    with fp32 on >= 0.9 of the steps at a mean KL <= 0.05 (random Lite weights; int8-dynamic's
    agreement reported beside it)."""
    int8 = r["int8"]
    need = min(PACKET_RATE, 0.7 * int8["bound_packets_per_s"])
    checks = [
        ("Lite fp32 end to end (batch 1, CFG 3) >= 0.7x its bandwidth bound", r["fp32"]["ratio_to_bound"], 0.7),
        ("Lite int8 end to end (batch 1, CFG 3) >= 0.7x its bandwidth bound", int8["ratio_to_bound"], 0.7),
        (f"Lite int8 end to end (batch 1, CFG 3) >= {need:.1f} packets/s (min(12.5, 0.7x bound))",
         int8["packets_per_s"], need),
    ]  # fmt: skip
    for name in ("int8", "int8-dynamic"):
        checks.append((f"Lite {name} top-1 agreement with fp32 >= 0.9 (random weights, reported)",
                       r[name]["top1_agreement"], 0.9))  # fmt: skip
    out = {}
    for label, value, bound in checks:
        out[label] = value >= bound
        print(f"{'PASS' if value >= bound else 'FAIL'}  {label}: {value:.2f} (>= {bound:g})")
    for name in ("int8", "int8-dynamic"):
        ok = r[name]["mean_kl"] <= 0.05
        out[f"Lite {name} mean KL against fp32 <= 0.05 (random weights, reported)"] = ok
        print(
            f"{'PASS' if ok else 'FAIL'}  Lite {name} mean KL against fp32 <= 0.05: {r[name]['mean_kl']:.4f}"
        )
    return out


def print_precisions(rows: dict, args) -> None:
    """The per-precision table: packets/s, x real time, MB per packet, the bound and the ratio to it."""
    bw = rows["fp32"]["bandwidth_gb_s"]
    read = rows["fp32"].get("read_bandwidth_gb_s")
    print(f"Lite, batch 1, CFG 3, {args.precision_packets} packets, {args.precision_threads} threads; "
          f"triad bandwidth {bw:.1f} GB/s ({args.precision_threads} threads, 3 x 256 MB)"
          + (f"; read-only {read:.1f} GB/s (sum of 1 GB; 'read' = the ratio to its bound)" if read else ""))  # fmt: skip
    print(f"  {'path':<12}{'packets/s':>11}{'x real':>8}{'MB/packet':>11}{'bound':>8}{'ratio':>7}{'read':>6}"
          f"{'top-1 (± se)':>15}{'KL':>8}")  # fmt: skip
    for name, row in rows.items():
        agree = ""
        if "top1_agreement" in row:
            se = f" ± {row['top1_agreement_se']:.3f}" if "top1_agreement_se" in row else ""
            agree = f"{row['top1_agreement']:>7.3f}{se}{row['mean_kl']:>8.4f}"
        print(f"  {name:<12}{row['packets_per_s']:>11.2f}{row['packets_per_s'] / PACKET_RATE:>8.2f}"
              f"{row['bytes_per_packet'] / 1e6:>11.0f}{row['bound_packets_per_s']:>8.1f}"
              f"{row['ratio_to_bound']:>7.2f}{row.get('ratio_to_read_bound', float('nan')):>6.2f}{agree}")  # fmt: skip
    print("  bytes per packet by module (MB): " + "; ".join(
        f"{name}: " + ", ".join(f"{k} {v / 1e6:.1f}" for k, v in row["bytes_per_module"].items())
        for name, row in rows.items() if name in ("baseline", "int8", "int8-dynamic")))  # fmt: skip


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
