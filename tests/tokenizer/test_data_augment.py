"""CodecDataModule's heading, mirror and pose augmentation and oversampling: statistics and which split is touched."""

from __future__ import annotations

import numpy as np
import pytest

from semoco_motion.augment.heading import heading_symmetric_stats
from semoco_motion.augment.mirror import mirror_mixed_stats
from semoco_motion.augment.pose_jitter import jittered_channels
from semoco_motion.stats import NormStats
from semoco_motion.umr import SOMA77_LAYOUT
from semoco_tokenizer.train.data import CodecDataModule


def test_augmented_module_describes_the_augmented_data(tiny_corpus):
    corpus_stats = NormStats.load(tiny_corpus / "stats.json")
    plain = CodecDataModule(str(tiny_corpus), batch_size=4)
    assert np.array_equal(plain.stats.std, corpus_stats.std)
    dm = CodecDataModule(str(tiny_corpus), batch_size=4, heading_augment=True, mirror_augment=True,
                         oversample={"synthetic": 6})  # fmt: skip
    want = heading_symmetric_stats(mirror_mixed_stats(corpus_stats, SOMA77_LAYOUT))
    assert np.array_equal(dm.stats.mean, want.mean) and np.array_equal(dm.stats.std, want.std)
    train, val = dm._dataset("train", True), dm._dataset("val", False)
    assert train.heading_augment and train.mirror_augment and train.oversample == {"synthetic": 6}
    assert not val.heading_augment and not val.mirror_augment and not val.oversample
    # the validation windows are the corpus's own, normalised with the module's statistics
    first = next(iter(val))
    n = int(first["lengths"][0])
    assert np.isfinite(first["records"][0, :n].numpy()).all()
    per_clip: dict[str, int] = {}
    for w in train:
        per_clip[w["key"]] = per_clip.get(w["key"], 0) + 1
    assert set(per_clip.values()) == {6}


def test_pose_jittered_module_measures_the_jittered_statistics(tiny_corpus):
    corpus_stats = NormStats.load(tiny_corpus / "stats.json")
    dm = CodecDataModule(str(tiny_corpus), batch_size=4, pose_augment=0.5, pose_stats_windows=16)
    changed = jittered_channels()
    # only the channels the jitter changes get other statistics, and those never narrower
    assert np.array_equal(dm.stats.mean[~changed], corpus_stats.mean[~changed])
    assert np.array_equal(dm.stats.std[~changed], corpus_stats.std[~changed])
    assert (dm.stats.std[changed] >= corpus_stats.std[changed]).all()
    assert (dm.stats.std[changed] > corpus_stats.std[changed]).mean() > 0.5
    # the same sample windows give the same statistics (saved with the codec)
    again = CodecDataModule(str(tiny_corpus), batch_size=4, pose_augment=0.5, pose_stats_windows=16)
    assert np.array_equal(dm.stats.std, again.stats.std)
    train, val = dm._dataset("train", True), dm._dataset("val", False)
    assert train.pose_augment == 0.5 and val.pose_augment == 0.0


def test_leg_jitter_reaches_the_statistics_and_the_training_reader(tiny_corpus):
    corpus_stats = NormStats.load(tiny_corpus / "stats.json")
    dm = CodecDataModule(str(tiny_corpus), batch_size=4, pose_augment=0.5, pose_augment_legs=True,
                         pose_stats_windows=16)  # fmt: skip
    legs_only = jittered_channels(legs=True) & ~jittered_channels()
    legs_only[SOMA77_LAYOUT.contacts] = False
    assert (dm.stats.std[legs_only] >= corpus_stats.std[legs_only]).all()
    assert (dm.stats.std[legs_only] > corpus_stats.std[legs_only]).mean() > 0.3  # the legs already move
    contacts = SOMA77_LAYOUT.contacts
    assert np.array_equal(dm.stats.std[contacts], corpus_stats.std[contacts])
    assert dm._dataset("train", True).pose_augment_legs and not dm._dataset("val", False).pose_augment


def test_rotation_floor_raises_the_rotation_spreads_only(tiny_corpus):
    plain = CodecDataModule(str(tiny_corpus), batch_size=4, heading_augment=True)
    floored = CodecDataModule(str(tiny_corpus), batch_size=4, heading_augment=True, rotation_std_floor=0.1)
    rot = np.zeros(SOMA77_LAYOUT.dim, bool)
    rot[SOMA77_LAYOUT.rotations] = True
    both = np.zeros(SOMA77_LAYOUT.dim, bool)
    both[SOMA77_LAYOUT.root_rotation] = both[SOMA77_LAYOUT.joint_rotations] = True
    assert np.array_equal(rot, both)  # the root's and the joints' 6D channels, nothing else
    assert (floored.stats.std[rot] >= 0.1 - 1e-7).all()
    assert np.array_equal(floored.stats.std[rot], np.maximum(plain.stats.std[rot], np.float32(0.1)))
    assert (plain.stats.std[rot] < 0.1).any()  # the floor is not a no-op on this corpus
    assert np.array_equal(floored.stats.std[~rot], plain.stats.std[~rot])
    assert np.array_equal(floored.stats.mean, plain.stats.mean)
    with pytest.raises(ValueError, match="rotation_std_floor"):
        CodecDataModule(str(tiny_corpus), batch_size=4, rotation_std_floor=-1.0)
