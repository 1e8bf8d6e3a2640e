"""The README's `semoco-motion` commands, run as a user would (through main())."""

import json

import pytest
from PIL import Image

from semoco_motion.cli import main
from semoco_motion.io.npz import load_motion

from ..conftest import assimp_file


def test_import_info_umr_render_export(tmp_path, capsys):
    bvh = assimp_file("01_01.bvh")
    out = tmp_path / "cmu.npz"
    assert main(["import", str(bvh), "--out", str(out)]) == 0  # not SOMA77's joints: the default map, cmu
    assert "with map 'cmu': mean bone-direction error" in capsys.readouterr().out
    m = load_motion(out)
    assert m.skeleton.name == "soma77" and m.fps == 50.0

    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == m.num_frames and info["feature_dim"] == 499 and info["skeleton"] == "soma77"
    assert info["seconds"] == pytest.approx(m.num_frames / 50.0, abs=1e-3)

    assert main(["umr", "encode", str(out), "--out", str(tmp_path / "u.npz")]) == 0
    assert main(["umr", "decode", str(tmp_path / "u.npz"), "--out", str(tmp_path / "back.npz")]) == 0
    back = load_motion(tmp_path / "back.npz")
    assert (back.joints() - m.joints()).abs().max() < 1e-4

    gif = tmp_path / "side.gif"
    assert (
        main(["render", str(out), str(tmp_path / "back.npz"), "--out", str(gif), "--max-frames", "20"]) == 0
    )
    with Image.open(gif) as im:
        assert im.n_frames > 1 and im.size[0] > im.size[1]  # two panels side by side

    assert main(["export-bvh", str(out), "--out", str(tmp_path / "m.bvh")]) == 0
    assert (tmp_path / "m.bvh").read_text().startswith("HIERARCHY")
    # our own BVH has SOMA77's joints: without --map it is read as SOMA77, not retargeted
    capsys.readouterr()
    again = tmp_path / "again.npz"
    assert main(["import", str(tmp_path / "m.bvh"), "--raw", "--out", str(again)]) == 0
    assert "not retargeted" in capsys.readouterr().out
    assert (load_motion(again).joints() - m.joints()).abs().max() < 1e-4


def test_errors_name_the_input(tmp_path, capsys):
    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    assert main(["import", str(bad), "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert "broken.bvh" in err
    assert not (tmp_path / "x.npz").exists()
    assert main(["info", str(tmp_path / "missing.npz")]) == 2
    assert "missing.npz" in capsys.readouterr().err
    good = assimp_file("01_01.bvh")
    assert main(["import", str(good), "--map", "nosuchmap", "--out", str(tmp_path / "y.npz")]) == 2
    assert "nosuchmap" in capsys.readouterr().err
