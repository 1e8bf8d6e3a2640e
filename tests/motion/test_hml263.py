"""HumanML3D's 263-D features: canonicalisation, the feature layout, the positions' inverse, the command."""

from __future__ import annotations

import numpy as np
import pytest

from semoco_motion import MotionInputError
from semoco_motion.cli import main as motion_main
from semoco_motion.io import hml263
from semoco_motion.io.npz import save_motion
from semoco_motion.synth import synthesize_clip


@pytest.fixture(scope="module")
def joints() -> np.ndarray:
    """SMPL-22 positions of a synthetic walking / turning clip at 20 fps."""
    return hml263.soma77_motion_to_smpl22(synthesize_clip(1, 5).motion)


def _yaw(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def test_positions_come_back_from_the_features(joints):
    features, canonical = hml263.positions_to_hml263(joints)
    assert features.shape == (joints.shape[0] - 1, hml263.FEATURE_DIM)
    recovered = hml263.hml263_to_positions(features)
    assert np.abs(recovered - canonical[:-1]).max() < 1e-4


def test_canonical_frame(joints):
    canonical = hml263.canonicalize(joints)
    assert abs(canonical[..., 1].min()) < 1e-9  # on the floor
    assert np.allclose(canonical[0, 0, [0, 2]], 0.0, atol=1e-9)  # frame 0's root over the origin
    assert np.allclose(hml263.facing(canonical)[0], [0.0, 0.0, 1.0], atol=1e-9)  # facing +Z
    lengths = np.linalg.norm(hml263.reference_offsets(), axis=-1)
    bones = [
        np.linalg.norm(canonical[:, j] - canonical[:, p], axis=-1)
        for j, p in enumerate(hml263.SMPL22_PARENTS)
    ]
    for j in range(1, 22):  # the reference skeleton's bone lengths in every frame
        assert np.allclose(bones[j], lengths[j], atol=1e-9)


def test_features_ignore_where_and_which_way_the_motion_starts(joints):
    features, _ = hml263.positions_to_hml263(joints)
    moved = joints @ _yaw(2.1).T + np.array([4.0, 0.3, -1.5])
    again, _ = hml263.positions_to_hml263(moved)
    assert np.abs(again - features).max() < 1e-9


def test_feature_parts(joints):
    features, canonical = hml263.positions_to_hml263(joints)
    # root height; local positions of frame 0 are the canonical ones relative to the root (heading = identity)
    assert np.allclose(features[:, 3], canonical[:-1, 0, 1])
    assert np.allclose(
        features[0, 4:67].reshape(21, 3), canonical[0, 1:] - canonical[0, 0] * [1, 0, 1], atol=1e-9
    )
    six = features[:, 67:193].reshape(-1, 21, 2, 3)  # two unit, orthogonal matrix columns per joint
    assert np.allclose(np.linalg.norm(six, axis=-1), 1.0, atol=1e-9)
    assert np.abs(np.sum(six[..., 0, :] * six[..., 1, :], axis=-1)).max() < 1e-9
    contacts = features[:, 259:]
    assert set(np.unique(contacts)) <= {0.0, 1.0}
    # a standing pose: every foot joint in contact
    still, _ = hml263.positions_to_hml263(np.repeat(joints[:1], 10, axis=0))
    assert (still[:, 259:] == 1.0).all() and np.allclose(still[:, :3], 0.0)


def test_resampling_and_bad_input(joints):
    at40 = hml263.resample_positions(np.repeat(joints, 2, axis=0)[: 2 * joints.shape[0] - 1], 40.0)
    assert at40.shape[0] == joints.shape[0]
    with pytest.raises(MotionInputError, match=r"\[T, 22, 3\]"):
        hml263.positions_to_hml263(np.zeros((10, 21, 3)))
    with pytest.raises(MotionInputError, match="at least 2"):
        hml263.positions_to_hml263(np.zeros((1, 22, 3)))


def test_command_writes_features(tmp_path, joints, capsys):
    motion_path = tmp_path / "walk.npz"
    save_motion(synthesize_clip(1, 5).motion, motion_path)
    out = tmp_path / "walk.263.npy"
    assert motion_main(["export-hml263", str(motion_path), "--out", str(out)]) == 0
    features = np.load(out)
    assert features.dtype == np.float32 and features.shape == (joints.shape[0] - 1, 263)
    npy = tmp_path / "joints.npy"
    np.save(npy, joints)
    assert motion_main(["export-hml263", str(npy), "--out", str(tmp_path / "b.npy")]) == 0
    assert np.allclose(np.load(tmp_path / "b.npy"), features, atol=1e-5)
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((5, 21, 3)))
    capsys.readouterr()
    assert motion_main(["export-hml263", str(bad), "--out", str(tmp_path / "c.npy")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.npy" in err[0] and not (tmp_path / "c.npy").exists()
