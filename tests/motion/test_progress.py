"""ProgressLog: periodic lines with step, loss, rate and time left; Lightning's noise silenced."""

from __future__ import annotations

import io
import logging
import re
import warnings

import lightning as L
import pytest
import torch
from lightning.pytorch.demos.boring_classes import BoringModel

from semoco_motion.train.progress import (
    ProgressLines,
    ProgressLog,
    format_duration,
    progress,
    quiet_lightning,
)


class _Logged(BoringModel):
    def training_step(self, batch, batch_idx):
        out = super().training_step(batch, batch_idx)
        self.log("train/loss", out["loss"], prog_bar=True)
        return out

    def validation_step(self, batch, batch_idx):
        out = super().validation_step(batch, batch_idx)
        self.log("val_loss", out["x"])
        return out


def _fit(tmp_path, progress: ProgressLog, **kwargs) -> L.Trainer:
    torch.manual_seed(0)
    ckpt = L.pytorch.callbacks.ModelCheckpoint(dirpath=tmp_path / "ckpt", monitor="val_loss")
    trainer = L.Trainer(max_steps=20, val_check_interval=10, logger=False, enable_model_summary=False,
                        default_root_dir=tmp_path, callbacks=[progress, ckpt], **kwargs)  # fmt: skip
    trainer.fit(_Logged())
    return trainer


def test_lines_name_step_loss_rate_and_time_left(tmp_path):
    out = io.StringIO()
    trainer = _fit(tmp_path, ProgressLog(every_s=None, every_n_steps=5, mode="always", stream=out))
    lines = out.getvalue().splitlines()
    train = [ln for ln in lines if ln.startswith("[train] step")]
    # the first step, then every 5 steps
    assert [int(re.search(r"step (\d+)/20", ln).group(1)) for ln in train] == [1, 5, 10, 15, 20]
    for ln in train:
        assert re.search(r"train/loss [-0-9.e]+ ", ln) and "val_loss" not in ln
        assert re.search(r"[0-9.]+ steps/s", ln) and re.search(r"left \d+:\d\d:\d\d", ln)
    assert "step 20/20 (100%)" in train[-1] and train[-1].endswith("left 0:00:00")
    val = [ln for ln in lines if ln.startswith("[val]")]
    assert len(val) == 2 and all(re.search(r"val_loss [-0-9.e]+", ln) for ln in val)
    assert lines[-1] == "[train] done: 20 steps in 0:00:00" or lines[-1].startswith("[train] done: 20 steps")
    # the tqdm bar was turned off in favour of the lines
    assert trainer.progress_bar_callback is not None and trainer.progress_bar_callback.is_disabled
    assert not any("warning" in ln for ln in lines)


def test_start_line_warns_of_steps_no_validation_sees(tmp_path):
    # validated every 10 steps by step count: steps 21-25 would never reach the best checkpoint
    out = io.StringIO()
    trainer = L.Trainer(max_steps=25, val_check_interval=10, check_val_every_n_epoch=None, logger=False,
                        enable_model_summary=False, default_root_dir=tmp_path,
                        callbacks=[ProgressLog(every_s=None, every_n_steps=100, mode="always", stream=out)])  # fmt: skip
    trainer.fit(_Logged())
    warning = [ln for ln in out.getvalue().splitlines() if "warning" in ln]
    assert warning == [
        "[train] warning: max_steps 25 is not a multiple of val_check_interval 10: the last 5 steps are never "
        "validated, so the best checkpoint cannot be one of them"
    ]


def test_auto_mode_logs_when_output_is_not_a_terminal(tmp_path, monkeypatch):
    out = io.StringIO()
    monkeypatch.setattr("sys.stderr", io.StringIO())  # not a TTY
    _fit(tmp_path, ProgressLog(every_s=3600, stream=out))
    assert "[train] step 1/20" in out.getvalue() and "[train] done" in out.getvalue()


def test_auto_mode_is_quiet_on_a_terminal_with_a_bar(tmp_path, monkeypatch):
    out = io.StringIO()
    monkeypatch.setattr("semoco_motion.train.progress._interactive", lambda: True)
    trainer = _fit(tmp_path, ProgressLog(every_n_steps=1, stream=out))
    assert out.getvalue() == "" and not trainer.progress_bar_callback.is_disabled
    # without a bar there is nothing else to show progress: the lines come back
    _fit(tmp_path / "nobar", ProgressLog(every_s=3600, stream=out), enable_progress_bar=False)
    assert "[train] step 1/20" in out.getvalue()


def test_noise_is_silenced_and_real_warnings_stay(caplog):
    quiet_lightning()
    from lightning.fabric.utilities.rank_zero import rank_zero_info, rank_zero_warn

    with caplog.at_level(logging.INFO):
        rank_zero_info("💡 Tip: For seamless cloud logging ... litlogger")
        rank_zero_info("GPU available: False")
    assert "litlogger" not in caplog.text and "GPU available" in caplog.text
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        quiet_lightning()  # `simplefilter` reset the filters; the helper is idempotent and re-adds its own
        from torch.utils._pytree import LeafSpec

        LeafSpec()
        rank_zero_warn("a real warning")
    messages = [str(w.message) for w in caught]
    assert not any("LeafSpec" in m for m in messages) and "a real warning" in messages


def test_format_duration():
    assert format_duration(3725.4) == "1:02:05" and format_duration(float("inf")) == "?"
    with pytest.raises(ValueError, match="mode"):
        ProgressLog(mode="sometimes")


def test_counter_lines_outside_lightning(monkeypatch):

    out = io.StringIO()
    with ProgressLines(4, "cache test", "clip", every_s=0, stream=out) as bar:
        for _ in range(4):
            bar.update()
    lines = out.getvalue().splitlines()
    assert (
        lines[0].startswith("[cache test] 1/4 clips (25%)") and "clips/s" in lines[0] and "left" in lines[0]
    )
    assert len(lines) == 5 and lines[-1].startswith("[cache test] 4/4 clips (100%)")
    monkeypatch.setattr("semoco_motion.train.progress._interactive", lambda: False)
    assert isinstance(progress(3, "x"), ProgressLines)
    silent = progress(3, "x", enabled=False)
    silent.update()
    silent.close()
