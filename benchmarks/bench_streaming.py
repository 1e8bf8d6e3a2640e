"""Streaming decode latency: packets of look-ahead and milliseconds from a packet's arrival to its frames.

For the paper and tiny codec configs on the CPU (random weights, random
codes: the cost does not depend on what the codes mean), 125 packets (10 s)
are pushed one at a time into :class:`semoco_tokenizer.streaming.StreamingDecoder`.
Per push we time the call (every decoder layer on its new positions + root integration); the
latency of packet ``p`` is the time from its push to the push that emits
its last frame, which is the ``lookahead_packets`` pushes after it: at the
model's real-time rate of 12.5 packets/s that is ``lookahead / 12.5`` s of
waiting for packets plus the compute time of the emitting push. Reported:
the look-ahead (packets and seconds), the compute per push (median, p95),
the compute of the final flush, and the offline decode of the whole
sequence for comparison; the target is a push well under one packet period
(80 ms), so that streaming keeps up with real time.

Run: ``python -m benchmarks bench_streaming`` or
``python -m benchmarks.bench_streaming [--threads 1] [--packets 125]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

PACKET_PERIOD_MS = 80.0  # 12.5 Hz


def _codec(name: str):
    from semoco_tokenizer.models import CodecConfig, SeMoCo

    torch.manual_seed(0)
    codec = SeMoCo(getattr(CodecConfig, name)()).eval()
    for key, buf in codec.named_buffers():
        if key.endswith(".embedding"):
            buf.normal_()
    return codec


def measure(name: str, packets: int) -> dict:
    from semoco_motion.skeleton import get_skeleton
    from semoco_motion.stats import NormStats
    from semoco_motion.umr import canonical_anchor
    from semoco_tokenizer.inference import decode_codes
    from semoco_tokenizer.streaming import StreamingDecoder

    codec = _codec(name)
    dim = codec.config.input_dim
    stats = NormStats(np.zeros(dim, np.float32), np.full(dim, 0.02, np.float32), 1)
    anchor = canonical_anchor(get_skeleton(codec.config.skeleton))
    codes = torch.randint(0, codec.config.codebook_size, (packets, codec.config.num_codes))
    stream = StreamingDecoder(codec, stats, anchor)
    push_ms, emitted = [], []
    for t in range(packets):
        t0 = time.perf_counter()
        m = stream.push(codes[t])
        push_ms.append(1e3 * (time.perf_counter() - t0))
        emitted.append(m.num_frames)
    t0 = time.perf_counter()
    stream.flush()
    flush_ms = 1e3 * (time.perf_counter() - t0)
    t0 = time.perf_counter()
    decode_codes(codec, stats, codes)
    offline_ms = 1e3 * (time.perf_counter() - t0)
    look = stream.lookahead_packets
    steady = np.array(push_ms[look + 1 :])  # pushes that emit frames
    return {
        "config": name,
        "lookahead_packets": look,
        "lookahead_s": look / codec.config.packet_rate,
        "first_frames_at_packet": int(np.flatnonzero(emitted)[0]),
        "push_ms_median": float(np.median(steady)),
        "push_ms_p95": float(np.percentile(steady, 95)),
        "flush_ms": flush_ms,
        "offline_decode_ms": offline_ms,
        "arrival_to_frames_ms": look * PACKET_PERIOD_MS + float(np.median(steady)),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1)  # one stream is a small sequential job
    p.add_argument("--packets", type=int, default=125)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    print(f"streaming decode, CPU, {a.threads} threads, {a.packets} packets pushed one at a time")
    print("config  look-ahead     first frames  push ms (median / p95)  flush ms  offline ms  "
          "arrival->frames at 12.5 Hz  target push < 80 ms")  # fmt: skip
    for name in ("tiny", "paper"):
        r = measure(name, a.packets)
        ok = "ok" if r["push_ms_p95"] < PACKET_PERIOD_MS else "MISSED"
        print(f"{name:6s}  {r['lookahead_packets']:2d} pk = {r['lookahead_s']:.2f} s  "
              f"after pk {r['first_frames_at_packet']:3d}  {r['push_ms_median']:8.2f} / {r['push_ms_p95']:6.2f}"
              f"        {r['flush_ms']:7.2f}  {r['offline_decode_ms']:9.2f}  "
              f"{r['arrival_to_frames_ms']:7.0f} ms = look-ahead + push   {ok}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
