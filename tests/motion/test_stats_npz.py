import numpy as np
import pytest
import torch

from semoco_motion import MotionInputError
from semoco_motion.io.npz import load_motion, save_motion
from semoco_motion.stats import NormStats, RunningStats
from semoco_motion.umr import SOMA77_LAYOUT, encode_umr


def test_streaming_stats_equal_batch_stats():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(1000, 6, generator=g, dtype=torch.float64) * torch.tensor([1, 2, 3, 0.5, 0, 1e-4]) + 3
    a, b = RunningStats(6), RunningStats(6)
    for chunk in x[:300].split(37):
        a.update(chunk)
    b.update(x[300:])
    a.merge(b)
    stats = a.finalize()
    assert np.allclose(stats.mean, x.mean(0).numpy(), atol=1e-5)
    std = x.std(0).numpy()
    assert np.allclose(stats.std[:4], std[:4], rtol=1e-5)
    assert stats.std[4] == 1.0  # constant channel
    assert stats.std[5] == pytest.approx(1e-3)  # floored


def test_std_floor_raises_only_the_chosen_narrow_channels():
    stats = NormStats(np.arange(4, dtype=np.float32), np.array([0.01, 0.5, 0.02, 0.003], np.float32), 10)
    floored = stats.with_std_floor(np.array([True, True, False, True]), 0.1)
    assert floored.std.tolist() == pytest.approx([0.1, 0.5, 0.02, 0.1])
    assert np.array_equal(floored.mean, stats.mean) and floored.count == 10
    assert stats.std[0] == pytest.approx(0.01)  # a new object; the original is untouched
    assert stats.with_std_floor(slice(1, 3), 0.1).std.tolist() == pytest.approx([0.01, 0.5, 0.1, 0.003])


def test_contacts_kept_binary_and_round_trip(tmp_path, motion):
    records = encode_umr(motion).records
    rs = RunningStats(499)
    rs.update(records)
    stats = rs.finalize(binary_channels=SOMA77_LAYOUT.contacts)
    z = stats.normalize(records)
    assert torch.equal(z[:, SOMA77_LAYOUT.contacts], records[:, SOMA77_LAYOUT.contacts])
    assert torch.allclose(stats.denormalize(z), records, atol=1e-5)
    stats.save(tmp_path / "stats.json")
    back = NormStats.load(tmp_path / "stats.json")
    assert np.array_equal(back.mean, stats.mean) and np.array_equal(back.std, stats.std)
    (tmp_path / "bad.json").write_text('{"mean": [0, 1], "std": [1, 0]}')
    with pytest.raises(MotionInputError, match="bad.json"):
        NormStats.load(tmp_path / "bad.json")


def test_npz_round_trip_and_errors(tmp_path, motion):
    path = tmp_path / "m.npz"
    save_motion(motion, path)
    back = load_motion(path)
    assert back.skeleton.same_topology(motion.skeleton) and back.fps == motion.fps
    assert back.captions == motion.captions and back.source == motion.source
    assert (back.joints() - motion.joints()).abs().max() < 1e-5
    with np.load(path, allow_pickle=False) as z:
        assert z["local_rotations"].shape == (motion.num_frames, 77, 4)
        assert z["joints"].shape == (motion.num_frames, 77, 3)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(MotionInputError, match="junk.npz"):
        load_motion(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(MotionInputError, match="missing keys"):
        load_motion(tmp_path / "other.npz")
    with np.load(path, allow_pickle=False) as z:
        data = dict(z)
    data["root_translation"][3, 1] = np.nan
    np.savez(tmp_path / "nan.npz", **data)
    with pytest.raises(MotionInputError, match="NaN"):
        load_motion(tmp_path / "nan.npz")


def test_failed_write_keeps_the_old_file(tmp_path, motion, monkeypatch):
    path = tmp_path / "m.npz"
    save_motion(motion, path)
    before = path.read_bytes()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(RuntimeError):
        save_motion(motion, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]
