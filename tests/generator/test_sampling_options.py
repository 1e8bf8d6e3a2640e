"""``--cfg``, ``--temperature`` and ``--top-p``: one check (``check_sampling``, run by the commands'
options) for every command that samples, before anything is read or written; the refusal names the
setting in the library's words (CFG scale, temperature, top-p)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from semoco_generator.cli import main
from semoco_generator.infer.sampling import SamplingConfig, checked_sampling, guide
from semoco_motion.errors import MotionInputError

#: The words a refusal names each option by.
WORDS = {"--cfg": "CFG scale", "--temperature": "temperature", "--top-p": "top-p"}

BAD = [
    ("--cfg", "-1"),
    ("--cfg", "nan"),
    ("--cfg", "inf"),
    ("--temperature", "0"),
    ("--temperature", "-0.5"),
    ("--temperature", "nan"),
    ("--temperature", "inf"),
    ("--top-p", "0"),
    ("--top-p", "1.5"),
    ("--top-p", "nan"),
]


def test_valid_edges_are_accepted_and_kept():
    assert checked_sampling(0.0, 1e-3, 1.0) == SamplingConfig(cfg_scale=0.0, temperature=1e-3, top_p=1.0)
    assert checked_sampling(1.0, 2.0, 1e-6, max_packets=7).max_packets == 7
    assert checked_sampling() == SamplingConfig()  # the reference defaults pass
    # cfg 0 (valid) samples the null text alone: the guided logits are the unconditional ones
    cond, uncond = torch.randn(2, 5), torch.randn(2, 5)
    torch.testing.assert_close(guide(torch.cat([cond, uncond]), 2, 0.0), uncond)


@pytest.mark.parametrize(("option", "value"), BAD)
def test_checked_sampling_names_the_option(option, value):
    kwargs = {"--cfg": "cfg_scale", "--temperature": "temperature", "--top-p": "top_p"}
    with pytest.raises(MotionInputError, match=f"^{WORDS[option]} "):
        checked_sampling(**{kwargs[option]: float(value)})


def test_commands_refuse_bad_settings_before_reading_anything(tmp_path, capsys):
    """``sample`` (all three options), ``predict`` and ``evaluate-prediction`` (no --cfg): status 2,
    one line naming the setting, though neither the model nor the codec exists; nothing written."""
    out = tmp_path / "out"
    nowhere = str(tmp_path / "nowhere")
    sample = ["sample", "--model", nowhere, "--codec", nowhere, "--text", "a person walks", "--out", str(out)]
    predict = ["predict", "--model", nowhere, "--codec", nowhere, "--motion", nowhere, "--out", str(out)]
    evaluate = ["evaluate-prediction", "--model", nowhere, "--codec", nowhere, "--corpus", nowhere,
                "--out", str(out / "report.json")]  # fmt: skip
    runs = [[*sample, o, v] for o, v in BAD]
    runs += [[*cmd, o, v] for cmd in (predict, evaluate) for o, v in BAD if o != "--cfg"]
    for argv in runs:
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"semoco-generator: error: {WORDS[argv[-2]]} "), (
            argv,
            err,
        )
        assert not out.exists()
    # a valid value gets past the check: the missing model is what is refused then
    capsys.readouterr()
    assert main([*sample, "--cfg", "0", "--temperature", "0.5", "--top-p", "1"]) == 2
    assert nowhere in capsys.readouterr().err


def test_a_seed_out_of_range_is_one_line_not_a_traceback(tmp_path, capsys):
    """A seed torch cannot take (``2**70``, as a new user might type) is refused with status 2 and one
    line naming the seed and its range, before the (missing) model is read; nothing written."""
    out = tmp_path / "out"
    nowhere = str(tmp_path / "nowhere")
    huge = "1180591620717411303424"
    runs = [
        ["sample", "--model", nowhere, "--codec", nowhere, "--text", "a person walks", "--seed", huge],
        ["sample", "--model", nowhere, "--codec", nowhere, "--text", "a person walks", "--seed", "-1"],
        ["predict", "--model", nowhere, "--codec", nowhere, "--motion", nowhere, "--seed", huge],
        ["evaluate-prediction", "--model", nowhere, "--codec", nowhere, "--corpus", nowhere, "--seed", huge],
        ["evaluate", "--model", nowhere, "--codec", nowhere, "--evaluator", nowhere, "--packets", nowhere,
         "--corpus", nowhere, "--text-store", nowhere, "--seed", huge],
    ]  # fmt: skip
    for argv in runs:
        capsys.readouterr()
        assert main([*argv, "--out", str(out)]) == 2, argv
        captured = capsys.readouterr()
        err = captured.err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"semoco-generator: error: seed {argv[-1]}: "), (argv, err)
        assert "Traceback" not in captured.err + captured.out and nowhere not in err[0]
        assert not out.exists()


def test_serve_page_uses_the_same_check():
    from semoco_generator.serve.text_to_motion import GeneratorApp

    app = SimpleNamespace(encoder=SimpleNamespace(count_tokens=lambda _: 3), max_tokens=64, rate=12.5,
                          max_packets=100, generate=None)  # fmt: skip
    for cfg in (-1.0, float("nan"), float("inf")):
        with pytest.raises(MotionInputError, match="^CFG scale"):
            GeneratorApp.make_request(app, None, "a person walks", 0.0, cfg, 0, 1)
    assert GeneratorApp.make_request(app, None, "a person walks", 0.0, 0.5, 0, 1).cfg == 0.5
