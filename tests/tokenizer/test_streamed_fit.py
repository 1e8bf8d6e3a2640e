"""``semoco-tokenizer fit`` from a corpus served over HTTP (a loopback server the test starts and
stops) and through ``pipe:cat`` trains the same codec, to the bit, as from the local folder."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from tests.loopback import serve

from .conftest import FAST, TEACHER_WIDTH, tiny_logger


def _fit(corpus: str, teacher: Path, root: Path) -> dict[str, torch.Tensor]:
    from semoco_tokenizer.train.cli import run_lightning

    codec = json.dumps({"semantic_dim": TEACHER_WIDTH})
    cli = run_lightning("fit", ["--config", "tiny.yaml", "--data.corpus_dir", corpus, "--model.teacher_dir",
                                str(teacher), "--model.codec", codec, "--trainer.max_steps", "3",
                                "--trainer.default_root_dir", str(root), "--trainer.logger", tiny_logger(root),
                                *FAST])  # fmt: skip
    return {k: v.detach().clone() for k, v in cli.model.state_dict().items()}


def test_fit_from_http_and_pipe_equals_the_local_folder(
    tiny_corpus: Path, tiny_teacher: Path, tmp_path: Path
):
    local = _fit(str(tiny_corpus), tiny_teacher, tmp_path / "local")
    with serve(tiny_corpus) as url:
        remote = _fit(url, tiny_teacher, tmp_path / "http")
    piped = _fit(f"pipe:cat {tiny_corpus}/{{path}}", tiny_teacher, tmp_path / "pipe")
    for other in (remote, piped):
        assert other.keys() == local.keys()
        assert all(torch.equal(other[k], local[k]) for k in local)


def test_evaluate_from_http_equals_the_local_folder(tiny_codec: Path, tiny_corpus: Path, tmp_path: Path):
    from semoco_tokenizer.evaluate import EvaluateOptions, evaluate_codec

    def figures(report: dict) -> dict:
        return {k: report[k] for k in ("overall", "per_source", "physics")}

    local = evaluate_codec(EvaluateOptions(tiny_codec, tiny_corpus, tmp_path / "local.json", gif=False))
    with serve(tiny_corpus) as url:
        remote = evaluate_codec(EvaluateOptions(tiny_codec, url, tmp_path / "http.json", gif=False))
    assert figures(remote) == figures(local)
