"""What the 3D viewer shows (no browser needed): clips from files, bone colours, growing clips, axes."""

from __future__ import annotations

import numpy as np
import pytest

from semoco_motion.errors import MotionInputError
from semoco_motion.io.bvh import write_bvh
from semoco_motion.io.npz import save_motion
from semoco_motion.render import SIDE_COLORS
from semoco_motion.viewer.app import to_scene
from semoco_motion.viewer.clips import ViewClip, load_clip
from tests.conftest import random_motion


def test_clips_from_npz_and_bvh_with_sided_colours(tmp_path) -> None:
    m = random_motion(20)
    m.captions, m.source = ["a caption"], "somewhere"
    save_motion(m, tmp_path / "a.npz")
    write_bvh(m, tmp_path / "b.bvh")
    a, b = load_clip(tmp_path / "a.npz"), load_clip(tmp_path / "b.bvh")
    assert (a.caption, a.source, b.source) == ("a caption", "somewhere", "b.bvh")
    assert a.num_frames == b.num_frames == 20 and a.finished
    np.testing.assert_allclose(a.frame(5), m.joints()[5].numpy(), atol=1e-5)
    names = m.skeleton.joint_names
    for k, child in enumerate(a.children):
        side = 1 if "left" in names[child].lower() else -1 if "right" in names[child].lower() else 0
        assert tuple(a.colors[k, 0]) == SIDE_COLORS[side]
    seg = a.segments(3)
    assert seg.shape == (len(a.children), 2, 3)
    np.testing.assert_allclose(seg[:, 1], a.frame(3)[a.children])
    np.testing.assert_allclose(seg[:, 0], a.frame(3)[a.parents])


def test_a_growing_clip_and_the_scene_axes() -> None:
    m = random_motion(12)
    clip = ViewClip(m.skeleton, m.fps, finished=False)
    joints = m.joints().numpy()
    clip.append(joints[:5])
    assert clip.num_frames == 5 and not clip.finished
    clip.append(joints[5:])
    clip.finish()
    assert clip.num_frames == 12 and np.array_equal(clip.frame(99), joints[-1])
    with pytest.raises(RuntimeError):
        clip.append(joints[:1])
    # y up -> z up, a proper rotation (handedness kept)
    p = np.array([[1.0, 2.0, 3.0]])
    assert to_scene(p).tolist() == [[1.0, -3.0, 2.0]]
    basis = to_scene(np.eye(3))
    assert np.isclose(np.linalg.det(basis), 1.0)


def test_load_clip_refuses(tmp_path) -> None:
    with pytest.raises(MotionInputError, match="no such file"):
        load_clip(tmp_path / "missing.npz")
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(MotionInputError, match="reads .npz, .bvh"):
        load_clip(tmp_path / "x.txt")
