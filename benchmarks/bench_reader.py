"""Corpus reader throughput: training windows per second against what one codec step consumes.

The reference says a width-512 codec training step at batch 32 x 64 frames
takes about 0.75 s on 2 CPU cores, so the reader must supply at least
32 / 0.75 = 43 windows per second to keep it busy. This builds a small
synthetic corpus in a temporary folder (unless ``--corpus`` names one),
reads its train split with 0 and 2 DataLoader workers, and prints both
numbers and their ratio. Then the same with the augmentations of the demo's
tiny codec (a random yaw per window, pose jitter on half of them, joints for
the teacher), whose steps take about 0.2 s: the jitter of 32 windows in one
pass (the reader's ``AUGMENT_CHUNK``) against window by window.

The shard reader itself: the WebDataset pipeline (:mod:`semoco_motion.corpus.stream`) against the
project's earlier ``tarfile`` loop (``iter_shard`` below, kept here only for this comparison), in the
same run, from local disk (target: the pipeline within 15% of the loop) and from a loopback HTTP
server; both figures go to ``runs/bench/reader.json`` (``scripts/results.py render --bench runs/bench`` shows them).

Run: ``python -m benchmarks bench_reader`` or ``python -m benchmarks.bench_reader [--corpus DIR]``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from torch.utils.data import DataLoader

from semoco_motion.corpus import CorpusDataset, Source, build_corpus, collate, dataset
from semoco_motion.corpus.sources import LoadResult, RawClip

BATCH = 32
STEP_S = 0.75  # reference.md: width-512 codec step, batch 32 x 64 frames, 2 CPU cores
NEEDED = BATCH / STEP_S
TINY_STEP_S = 0.2  # the demo's tiny codec step on two threads (tiny.yaml's comment: 0.197 s)
#: the augmentations of tokenizer/configs/tiny.yaml, as the reader sees them
TINY_AUGMENT = {"heading_augment": True, "pose_augment": 0.5, "with_joints": True}


def _random_clip(i: int) -> LoadResult:
    """A smooth random SOMA77 clip of 4 - 8 s, for when the synthesizer is not installed."""
    import torch

    from semoco_motion import Motion, soma77
    from semoco_motion.rotations import axis_angle_to_matrix

    g = torch.Generator().manual_seed(i)
    sk = soma77()
    n = int(200 + 200 * torch.rand(1, generator=g))
    t = torch.arange(n, dtype=torch.float32)[:, None, None] / 50.0
    aa = 0.3 * torch.sin(6.28 * (0.5 + torch.rand(1, sk.num_joints, 3, generator=g)) * t)
    aa[:, 0] = 0.0
    root = torch.stack([0.5 * t[:, 0, 0], torch.full((n,), 0.95), torch.zeros(n)], dim=-1)
    motion = Motion(sk, 50.0, root, axis_angle_to_matrix(aa))
    return LoadResult([RawClip(motion, f"{i:04d}", f"g{i // 4}", [f"clip {i}"])])


def build_bench_corpus(out: Path, clips: int) -> Path:
    """A corpus of ``clips`` synthetic clips (the procedural generator when present), 1 MiB shards."""
    try:
        from semoco_motion.synth import synthesize_clip  # noqa: F401

        sources: list = [f"synthetic:{clips}"]
    except ImportError:
        sources = [Source.from_loader("random", f"{__name__}:_random_clip", [(i,) for i in range(clips)])]
    build_corpus(sources, out, shard_mb=1.0, progress=False)
    return out


def windows_per_second(corpus: Path, num_workers: int, batches: int, **augment: object) -> float:
    """Windows/s of a DataLoader over the train split (after 2 warm-up batches)."""
    ds = CorpusDataset(corpus, "train", repeat=True, **augment)  # type: ignore[arg-type]
    loader = DataLoader(ds, batch_size=BATCH, collate_fn=collate, num_workers=num_workers)
    it = iter(loader)
    for _ in range(2):
        next(it)
    n, t0 = 0, time.perf_counter()
    for _ in range(batches):
        n += next(it)["records"].shape[0]
    return n / (time.perf_counter() - t0)


def iter_shard(path: str):
    """The earlier reader: ``(key, {ext: bytes})`` of a local shard with :mod:`tarfile` (seekable
    mode), members grouped by key, the end-of-archive marker checked after the last member."""
    key, sample = None, {}
    with tarfile.open(path, "r:") as tar:
        for info in tar:
            if not info.isreg():
                continue
            base = info.name.rsplit("/", 1)[-1]
            k, _, ext = base.partition(".")
            k = info.name[: len(info.name) - len(base)] + k
            if k != key:
                if key is not None:
                    yield key, sample
                key, sample = k, {}
            f = tar.extractfile(info)
            assert f is not None
            sample[ext] = f.read()
        end = tar.offset
    with open(path, "rb") as f:
        f.seek(end)
        if f.read(512).count(0) != 512:
            raise ValueError(f"{path}: truncated")
    if key is not None:
        yield key, sample


def _loop_samples(urls, handler=None):
    for url in urls:
        for key, members in iter_shard(url):
            yield {"__key__": key, "__url__": url, **members}


@contextlib.contextmanager
def earlier_reader():
    """CorpusDataset with its tar stage replaced by the earlier loop (everything after it unchanged)."""
    saved = dataset.tar_samples
    dataset.tar_samples = _loop_samples
    try:
        yield
    finally:
        dataset.tar_samples = saved


def compare_readers(corpus: Path, batches: int) -> dict[str, float]:
    """Windows/s of the pipeline and the earlier loop (local disk, same run), and of the pipeline over HTTP."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.loopback import serve

    out: dict[str, float] = {}
    for _ in range(2):  # alternate, keep the better of two: the machine is shared
        out["pipeline_local"] = max(out.get("pipeline_local", 0.0), windows_per_second(corpus, 0, batches))
        with earlier_reader():
            out["loop_local"] = max(out.get("loop_local", 0.0), windows_per_second(corpus, 0, batches))
    with serve(corpus) as url:
        out["pipeline_http"] = windows_per_second(url, 0, batches)  # type: ignore[arg-type]
    return {
        "windows_per_s_pipeline_local": round(out["pipeline_local"], 1),
        "windows_per_s_loop_local": round(out["loop_local"], 1),
        "pipeline_over_loop_local": round(out["pipeline_local"] / out["loop_local"], 3),
        "windows_per_s_pipeline_http": round(out["pipeline_http"], 1),
        "windows_per_s_codec_step_needs": round(NEEDED, 1),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--corpus", type=Path, default=None, help="an existing corpus (default: build one)")
    p.add_argument("--clips", type=int, default=48, help="clips of the temporary corpus")
    p.add_argument("--batches", type=int, default=60, help="batches of 32 windows timed per setting")
    # argv None = defaults: the `python -m benchmarks` runner calls main() with its own sys.argv
    args = p.parse_args([] if argv is None else argv)
    with tempfile.TemporaryDirectory() as tmp:
        corpus = args.corpus
        if corpus is None:
            t0 = time.perf_counter()
            corpus = build_bench_corpus(Path(tmp) / "corpus", args.clips)
            print(f"built a {args.clips}-clip corpus in {time.perf_counter() - t0:.1f} s")
        print(f"one codec step consumes {BATCH} windows in {STEP_S} s: {NEEDED:.1f} windows/s needed")
        figures = compare_readers(corpus, args.batches)
        print(f"shard reader, 0 workers: WebDataset pipeline {figures['windows_per_s_pipeline_local']:.1f} "
              f"windows/s, earlier tarfile loop {figures['windows_per_s_loop_local']:.1f} "
              f"(ratio {figures['pipeline_over_loop_local']:.3f}, target >= 0.85); over loopback HTTP "
              f"{figures['windows_per_s_pipeline_http']:.1f} windows/s")  # fmt: skip
        bench = Path(__file__).resolve().parents[1] / "runs" / "bench"
        bench.mkdir(parents=True, exist_ok=True)
        (bench / "reader.json").write_text(json.dumps(figures, indent=1) + "\n")
        for workers in (0, 2):
            rate = windows_per_second(corpus, workers, args.batches)
            print(
                f"reader, {workers} workers: {rate:8.1f} windows/s  ({rate / NEEDED:5.1f}x the codec's need)"
            )
        tiny_need = BATCH / TINY_STEP_S
        print(f"with tiny.yaml's augmentations, one tiny step consumes {BATCH} windows in {TINY_STEP_S} s: "
              f"{tiny_need:.1f} windows/s needed")  # fmt: skip
        chunk = dataset.AUGMENT_CHUNK
        try:
            for size in (1, chunk):
                dataset.AUGMENT_CHUNK = size
                rate = windows_per_second(corpus, 0, args.batches, **TINY_AUGMENT)
                print(f"augmented reader, 0 workers, {size:2d} windows a jitter pass: {rate:8.1f} windows/s  "
                      f"({rate / tiny_need:5.1f}x the tiny codec's need)")  # fmt: skip
        finally:
            dataset.AUGMENT_CHUNK = chunk


if __name__ == "__main__":
    main(sys.argv[1:])
