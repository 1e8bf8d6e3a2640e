"""matplotlib plots: the evaluation's CDF and level curve, and a fit run's loss and perplexity curves."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from semoco_motion.errors import MotionInputError
from semoco_tokenizer.plots import plot_cdf, plot_levels, plot_training, read_metrics_csv


def _drawn(path: str | Path, size: tuple[int, int] | None = None) -> None:
    """A PNG that holds a figure: right size, and many grey levels (axes, text, lines), not a blank."""
    path = Path(path)
    assert path.is_file() and path.stat().st_size > 5000
    with Image.open(path) as im:
        if size is not None:
            assert im.size == size
        assert len(set(im.convert("L").getdata())) > 30


def test_cdf_and_levels_pngs(tmp_path):
    rng = np.random.default_rng(0)
    _drawn(plot_cdf(tmp_path / "c.png", {"MPJPE-22": rng.gamma(3, 10, 40), "MPJPE-77": []}, "t"), (760, 500))
    curve = [{"levels": k, "mpjpe22_mm": 50 - 2 * k, "mpjpe77_mm": 60 - 2 * k, "pa_mpjpe22_mm": 40 - k}
             for k in range(16)]  # fmt: skip
    _drawn(plot_levels(tmp_path / "l.png", curve, 16, "levels"), (760, 500))


def test_training_plots_from_a_fit_run(tiny_run, tmp_path):
    files = plot_training(tiny_run["root"], tmp_path / "plots")  # the newest metrics.csv below the root
    assert Path(files["metrics_csv"]).name == "metrics.csv"
    _drawn(files["loss_png"], (760, 500))
    _drawn(files["perplexity_png"], (860, 500))
    series = read_metrics_csv(files["metrics_csv"])
    assert series["train/loss"][0].size >= 5 and "val_loss" in series
    assert sum(k.startswith("train/perplexity/") for k in series) == 16


def test_plot_command_writes_beside_metrics(tiny_run, tmp_path):
    from semoco_tokenizer.cli import main

    csv = Path(plot_training(tiny_run["root"], tmp_path / "first")["metrics_csv"])
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.csv").write_bytes(csv.read_bytes())
    assert main(["plot", str(run)]) == 0
    _drawn(run / "loss.png")
    _drawn(run / "perplexity.png")


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "not a Lightning metrics.csv"),
        ("epoch,loss\n0,1.0\n", "no 'step' column"),
        ("epoch,step,train/loss\n0,1,0.5\n0,2,0.4,9\n", "line 3"),
        ("epoch,step,train/loss\n0,1,zero\n", "line 2: not a number"),
        ("epoch,step,val_loss\n0,1,0.5\n", "no 'train/loss' column"),
    ],
)
def test_malformed_metrics_is_a_user_error(tmp_path, text, message):
    csv = _write(tmp_path / "run" / "metrics.csv", text)
    with pytest.raises(MotionInputError, match=message) as err:
        plot_training(tmp_path / "run")
    assert str(csv) in str(err.value)
    assert not (tmp_path / "run" / "loss.png").exists()


def test_missing_metrics_is_a_user_error(tmp_path):
    with pytest.raises(MotionInputError, match="no such run folder"):
        plot_training(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(MotionInputError, match=r"empty: no metrics.csv"):
        plot_training(tmp_path / "empty")


def test_plot_command_user_error_exits_2(tmp_path):
    (tmp_path / "empty").mkdir()
    run = subprocess.run([sys.executable, "-m", "semoco_tokenizer.cli", "plot", str(tmp_path / "empty")],
                         capture_output=True, text=True)  # fmt: skip
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert f"{tmp_path / 'empty'}: no metrics.csv" in run.stderr
    assert not list((tmp_path / "empty").iterdir())
