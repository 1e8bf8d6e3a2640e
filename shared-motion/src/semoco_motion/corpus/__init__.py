"""Embedded corpus: import real and synthetic motion, standardise it, shard it, read it back.

Build (``semoco-motion corpus build``, :func:`build_corpus`) writes::

    corpus/
      manifest.json          format, seed, sources + input hashes, pair / motion / group /
                             hour tables per source and split, shard list, dedup report
      stats.json             NormStats of the train records (contact channels 0/1 kept)
      skipped.json           [{"source", "file", "reason"}] for every dropped input
      train/shard-000000.tar WebDataset shards (also val/, test/)

Each shard sample (key ``<readable id>-<sha1[:10]>``) holds ``records.npy``
float32 ``[N-1, 499]`` (UMR499), ``anchor.npy`` float32 ``[465]``,
``joints.npy`` float32 ``[N, 77, 3]`` (metres, canonical, y up; for
evaluation) and ``json`` (format ``semoco-corpus-sample/1``: key, id, source,
group, split, captions, annotations (one per caption: where it came from),
actions, provenance, fps, frames, records, seconds, skeleton, content_hash,
``duplicates`` when copies were merged into it, and ``labels`` (``{"content",
"style"}``) and ``label`` (``content/style``) for a labelled source's clips).

One sample is one motion; several captions of one motion are one sample
with several captions, each counting as one text-motion pair.

Read with :class:`~semoco_motion.corpus.dataset.CorpusDataset` (training
windows or clips, normalised, split by node and worker) or
:func:`~semoco_motion.corpus.reader.iter_corpus_samples` (evaluation).
"""

from semoco_motion.corpus.build import DEFAULT_SEED, FORMAT, SAMPLE_FORMAT, build_corpus
from semoco_motion.corpus.cli import add_corpus_commands
from semoco_motion.corpus.dataset import CorpusDataset
from semoco_motion.corpus.info import corpus_info
from semoco_motion.corpus.reader import collate, iter_corpus_samples, load_manifest
from semoco_motion.corpus.sources import LoadResult, RawClip, Source, parse_source

__all__ = [
    "DEFAULT_SEED",
    "FORMAT",
    "SAMPLE_FORMAT",
    "CorpusDataset",
    "LoadResult",
    "RawClip",
    "Source",
    "add_corpus_commands",
    "build_corpus",
    "collate",
    "corpus_info",
    "iter_corpus_samples",
    "load_manifest",
    "parse_source",
]
