"""Codec encode / decode throughput (frames per second) and peak memory, tiny and paper configs.

Each (config, operation) runs in a fresh spawned process, so that one
measurement's freed-but-cached allocator memory does not hide the next
one's peak. Peak memory: on CUDA ``torch.cuda.max_memory_allocated``; on the
CPU the peak resident set size while the first call runs (sampled every
millisecond from ``/proc/self/statm``) minus the resident size just before
it, and the ``getrusage`` high-water-mark increase beside it. The first call
is the one measured because the allocator keeps what it freed: a second call
reuses it and shows almost nothing. Throughput is the mean of the calls after
that first one. The codec
runs in eval mode with codebooks initialised from one training batch of
random records (throughput does not depend on what the codes mean).

Run: ``python -m benchmarks bench_codec`` or
``python -m benchmarks.bench_codec [--device cuda] [--threads 1] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import threading
import time

#: (config, batch, frames): the paper config at a batch small enough for a CPU.
CASES = (("tiny", 8, 256), ("paper", 2, 256))


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


class _PeakRSS:
    """Highest resident set size seen by a 1 ms sampling thread while the block runs."""

    def __enter__(self) -> _PeakRSS:
        self.base = _rss_bytes()
        self.peak = self.base
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, _rss_bytes())
            time.sleep(0.001)

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, _rss_bytes())


def _measure(
    name: str, batch: int, frames: int, op: str, device: str, threads: int, repeats: int, queue
) -> None:
    import torch

    from semoco_tokenizer.models import CodecConfig, SeMoCo

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    config = CodecConfig.tiny() if name == "tiny" else CodecConfig.paper()
    model = SeMoCo(config).to(device)
    with torch.no_grad():
        model.train()(torch.randn(batch, 64, config.input_dim, device=device))  # initialise the codebooks
    model.eval()
    x = torch.randn(batch, frames, config.input_dim, device=device)
    # random codes: encoding here would warm the allocator up before decode's first call
    codes = torch.randint(0, config.codebook_size, (batch, frames // 4, config.num_codes), device=device)

    def run() -> None:
        with torch.no_grad():
            if op == "encode":
                model.encode(x)
            else:
                model.decode(codes)
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    # memory of the first call (a later call reuses what the allocator kept from it and shows nothing)
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
        run()
        peak = torch.cuda.max_memory_allocated() - base
        maxrss_delta = 0
    else:
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        with _PeakRSS() as p:
            run()
        peak = p.peak - p.base
        maxrss_delta = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024
    start = time.perf_counter()
    for _ in range(repeats):
        run()
    seconds = (time.perf_counter() - start) / repeats
    queue.put({
        "config": name, "op": op, "batch": batch, "frames": frames, "params": model.count_parameters(),
        "fps": batch * frames / seconds, "ms": seconds * 1e3, "peak_mb": peak / 2**20,
        "maxrss_delta_mb": maxrss_delta / 2**20,
    })  # fmt: skip


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(prog="bench_codec", description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (1 on a shared machine)")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--configs", nargs="+", default=[c[0] for c in CASES], choices=[c[0] for c in CASES])
    args = p.parse_args(argv if argv is not None else [])
    ctx = mp.get_context("spawn")
    rows = []
    print(f"device {args.device}, {args.threads} thread(s); frames/s: mean of {args.repeats} calls after the "
          "first; peak: memory increase during the first call")  # fmt: skip
    print(f"{'config':<7}{'op':<8}{'batch x frames':>15}{'params':>12}{'frames/s':>12}{'ms/call':>10}"
          f"{'peak MB':>10}{'maxrss+ MB':>12}")  # fmt: skip
    for name, batch, frames in CASES:
        if name not in args.configs:
            continue
        for op in ("encode", "decode"):
            q = ctx.Queue()
            proc = ctx.Process(target=_measure, args=(name, batch, frames, op, args.device, args.threads,
                                                      args.repeats, q))  # fmt: skip
            proc.start()
            row = q.get()
            proc.join()
            rows.append(row)
            print(f"{name:<7}{op:<8}{f'{batch} x {frames}':>15}{row['params']:>12,}{row['fps']:>12,.0f}"
                  f"{row['ms']:>10.1f}{row['peak_mb']:>10.1f}{row['maxrss_delta_mb']:>12.1f}", flush=True)  # fmt: skip
    return rows


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
