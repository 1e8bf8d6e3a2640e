"""Stick-figure renderer: GIF / MP4 / PNG output, layout, input errors, atomic writes."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from semoco_motion.errors import MotionInputError
from semoco_motion.kinematics import forward_kinematics
from semoco_motion.motion import Motion
from semoco_motion.render import (
    RenderClip,
    joint_sides,
    render_frame,
    render_motions,
    save_still,
    scene,
    text,
)
from semoco_motion.rotations import axis_angle_to_matrix
from semoco_motion.skeleton import soma77

SK = soma77()


def _walk_rotations(n: int, fps: float, phase: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """A crude walk: arms lowered and swinging, legs swinging, moving along +Z at 1.2 m/s."""
    t = torch.arange(n, dtype=torch.float64) / fps
    s = torch.sin(2 * math.pi * t + phase)
    aa = torch.zeros(n, SK.num_joints, 3, dtype=torch.float64)
    aa[:, SK.index("LeftArm"), 2] = -1.2
    aa[:, SK.index("RightArm"), 2] = 1.2
    aa[:, SK.index("LeftArm"), 0] = 0.5 * s
    aa[:, SK.index("RightArm"), 0] = -0.5 * s
    aa[:, SK.index("LeftLeg"), 0] = -0.5 * s
    aa[:, SK.index("RightLeg"), 0] = 0.5 * s
    root = torch.zeros(n, 3, dtype=torch.float64)
    root[:, 1] = float(SK.offsets[0, 1])
    root[:, 2] = 1.2 * t
    return root, axis_angle_to_matrix(aa)


def _walk_clip(n: int = 60, fps: float = 50.0, label: str = "walk", phase: float = 0.0) -> RenderClip:
    root, rot = _walk_rotations(n, fps, phase)
    _, pos = forward_kinematics(SK, root, rot)
    return RenderClip(
        positions=pos,
        parents=SK.parents,
        fps=fps,
        caption="a person walks forward swinging their arms",
        label=label,
        joint_names=SK.joint_names,
    )


def _walk_motion(n: int = 60, fps: float = 50.0) -> Motion:
    root, rot = _walk_rotations(n, fps)
    return Motion(SK, fps, root, rot, captions=["walking"], source="walk.npz")


def _figure_pixels(image: Image.Image) -> int:
    """Pixels in the red or blue of the figure's sides (background, grid and text are grey)."""
    a = np.asarray(image.convert("RGB")).astype(int)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    red = (r - np.maximum(g, b)) > 60
    blue = (b - np.maximum(r, g)) > 60
    return int((red | blue).sum())


def test_gif_two_clips_side_by_side(tmp_path: Path) -> None:
    clips = [_walk_clip(label="ground truth"), _walk_clip(label="reconstruction", phase=0.5)]
    out = render_motions(clips, tmp_path / "pair.gif", title="GT vs recon")
    assert out == tmp_path / "pair.gif"
    expected_size = render_frame(clips, 0, title="GT vs recon").size
    with Image.open(out) as im:
        assert im.format == "GIF"
        assert im.is_animated
        # 60 frames at 50 fps, subsampled to 25 fps
        assert im.n_frames == 30
        assert im.size == expected_size
        assert im.info.get("loop") == 0
        assert im.info.get("duration") == 40
    assert expected_size[0] == 2 * 360 and expected_size[1] > 360
    assert expected_size[0] % 2 == 0 and expected_size[1] % 2 == 0


def test_gif_stride_and_max_frames(tmp_path: Path) -> None:
    out = render_motions([_walk_clip()], tmp_path / "a.gif", stride=5, max_frames=7, size=(200, 160))
    with Image.open(out) as im:
        assert im.n_frames == 7
        assert im.width == 200
        assert im.info.get("duration") == 100  # 50 fps / 5


def test_figure_is_drawn_and_moves() -> None:
    clip = _walk_clip()
    first = render_frame([clip], 0)
    later = render_frame([clip], 30)
    w, h = first.size
    panel_top = h - 360
    panel = first.crop((0, panel_top, w, h))
    assert _figure_pixels(panel) > 300
    # nothing coloured in the text rows above the panel
    assert _figure_pixels(first.crop((0, 0, w, panel_top))) == 0
    assert not np.array_equal(np.asarray(first), np.asarray(later))


def test_floor_grid_is_drawn() -> None:
    clip = _walk_clip(n=1)
    image = np.asarray(render_frame([clip])).astype(int)
    h = image.shape[0]
    lower = image[h - 120 :, :, :]
    # grid lines are darker than the light background gradient around them
    assert (lower.mean(axis=-1) < 200).sum() > 100


def test_motion_objects_and_labels() -> None:
    m = _walk_motion()
    a = render_frame([m], 10)
    b = render_frame([RenderClip.from_motion(m)], 10)
    assert np.array_equal(np.asarray(a), np.asarray(b))
    single = render_frame(m, 10)  # a single clip without a list
    assert single.size == a.size
    clip = RenderClip.from_motion(m)
    assert clip.caption == "walking" and clip.label == "walk.npz"
    assert clip.positions.shape == (60, SK.num_joints, 3)


def test_shorter_clip_holds_its_last_frame() -> None:
    long_clip, short_clip = _walk_clip(n=60, label="long"), _walk_clip(n=20, label="short")
    clips = [long_clip, short_clip]
    at_end = render_frame(clips, 19)
    later = render_frame(clips, 59)
    w, h = at_end.size
    right_panel = (w // 2 + 1, 0, w, h)
    left_panel = (0, 0, w // 2, h)
    assert np.array_equal(np.asarray(at_end.crop(right_panel)), np.asarray(later.crop(right_panel)))
    assert not np.array_equal(np.asarray(at_end.crop(left_panel)), np.asarray(later.crop(left_panel)))
    with pytest.raises(MotionInputError, match="outside the timeline"):
        render_frame(clips, 60)
    assert np.array_equal(np.asarray(render_frame(clips, -1)), np.asarray(later))


def test_different_fps_share_one_timeline(tmp_path: Path) -> None:
    fast, slow = _walk_clip(n=50, fps=50.0), _walk_clip(n=30, fps=30.0)
    out = render_motions([fast, slow], tmp_path / "mixed.gif", stride=1)
    with Image.open(out) as im:
        assert im.n_frames == 50  # 1 s at the faster rate


def test_mp4(tmp_path: Path) -> None:
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    clips = [_walk_clip(n=25, label="a"), _walk_clip(n=25, label="b", phase=1.0)]
    out = render_motions(clips, tmp_path / "pair.mp4", size=(201, 151))
    assert out.stat().st_size > 0
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = reader.__next__()
    n = sum(1 for _ in reader)
    assert tuple(meta["size"]) == render_frame(clips, 0, size=(201, 151)).size
    assert meta["size"][0] % 2 == 0 and meta["size"][1] % 2 == 0
    assert n == 25
    assert meta["fps"] == pytest.approx(50.0)


def test_mp4_without_imageio_ffmpeg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    real_import = builtins.__import__

    def no_ffmpeg(name, *args, **kwargs):
        if name == "imageio_ffmpeg":
            raise ImportError("no imageio_ffmpeg")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ffmpeg)
    with pytest.raises(RuntimeError, match=r"imageio-ffmpeg.*\.gif"):
        render_motions([_walk_clip(n=3)], tmp_path / "x.mp4")
    assert not (tmp_path / "x.mp4").exists()


def test_png_still(tmp_path: Path) -> None:
    clips = [_walk_clip(), _walk_clip(label="other")]
    out = save_still(clips, tmp_path / "still.png", 12, title="a title")
    with Image.open(out) as im:
        assert im.format == "PNG"
        assert im.size == render_frame(clips, 12, title="a title").size
    with pytest.raises(MotionInputError, match="still.gif"):
        save_still(clips, tmp_path / "still.gif")


def test_bad_extension_names_the_path(tmp_path: Path) -> None:
    target = tmp_path / "anim.avi"
    with pytest.raises(MotionInputError, match="anim.avi"):
        render_motions([_walk_clip(n=3)], target)
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


def test_bad_clips_name_the_clip(tmp_path: Path) -> None:
    bad = _walk_clip(n=10, label="broken recon")
    pos = bad.positions.numpy().copy()
    pos[4, 7, 1] = np.nan
    bad.positions = pos
    with pytest.raises(MotionInputError, match="broken recon.*NaN"):
        render_motions([_walk_clip(n=10), bad], tmp_path / "x.gif")
    assert not (tmp_path / "x.gif").exists()

    empty = RenderClip(np.zeros((0, SK.num_joints, 3)), SK.parents, 30.0, label="nothing")
    with pytest.raises(MotionInputError, match="nothing.*empty"):
        render_frame([empty])
    wrong = RenderClip(np.zeros((5, 3, 3)), SK.parents, 30.0, label="wrong shape")
    with pytest.raises(MotionInputError, match=r"wrong shape.*\[N, 77, 3\]"):
        render_frame([wrong])
    with pytest.raises(MotionInputError, match="no clips"):
        render_frame([])
    with pytest.raises(MotionInputError, match="fps"):
        render_frame([RenderClip(np.zeros((2, 1, 3)), (-1,), 0.0, label="still")])


def test_failure_midway_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real_frame = scene.Scene.frame
    calls = {"n": 0}

    def flaky(self, k):
        calls["n"] += 1
        if calls["n"] > 5:
            raise RuntimeError("boom")
        return real_frame(self, k)

    monkeypatch.setattr(scene.Scene, "frame", flaky)
    for name in ("fail.gif", "fail.mp4"):
        if name.endswith(".mp4"):
            pytest.importorskip("imageio_ffmpeg")
        calls["n"] = 0
        with pytest.raises(RuntimeError, match="boom"):
            render_motions([_walk_clip(n=40)], tmp_path / name)
        assert not (tmp_path / name).exists()
    assert list(tmp_path.iterdir()) == []  # no temporary files left behind either

    # an existing file is left as it was
    existing = tmp_path / "keep.gif"
    existing.write_bytes(b"old")
    calls["n"] = 0
    with pytest.raises(RuntimeError, match="boom"):
        render_motions([_walk_clip(n=40)], existing)
    assert existing.read_bytes() == b"old"


def test_sides_from_names_or_x_sign() -> None:
    names = ("Hips", "LeftLeg", "right_knee", "Spine")
    assert joint_sides(np.zeros((4, 3)), names).tolist() == [0, 1, -1, 0]
    first = np.array([[0.0, 1.0, 0.0], [0.1, 0.5, 0.0], [-0.1, 0.5, 0.0], [0.005, 1.4, 0.0]])
    assert joint_sides(first, None).tolist() == [0, 1, -1, 0]


def test_caption_wrapping() -> None:
    font = text.load_font(12)
    lines = text.wrap("word " * 80, font, 150, 4)
    assert len(lines) == 4 and lines[-1].endswith("...")
    assert all(text.text_width(font, line) <= 150 for line in lines)
    long_word = text.wrap("x" * 200, font, 100, 10)
    assert all(text.text_width(font, line) <= 100 for line in long_word)


def test_ten_second_clip_renders_quickly(tmp_path: Path) -> None:
    clip = _walk_clip(n=500, fps=50.0)
    start = time.perf_counter()
    out = render_motions([clip], tmp_path / "long.gif")
    elapsed = time.perf_counter() - start
    with Image.open(out) as im:
        assert im.n_frames == 250
    # a few seconds on two cores; the bound is loose so a busy machine does not fail it
    assert elapsed < 20.0, f"rendering took {elapsed:.1f} s"
