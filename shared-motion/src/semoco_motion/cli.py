"""``semoco-motion``: import, convert, inspect and render motion; build corpora; text and retrieval.

Every command reads and writes the project's ``.npz`` motion file
(:mod:`semoco_motion.io.npz`) unless it says otherwise, and writes its outputs
atomically.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from semoco_motion.errors import MotionInputError, run_cli


def _cmd_import(args: argparse.Namespace) -> int:
    from semoco_motion.canonical import standardize
    from semoco_motion.io.npz import save_motion
    from semoco_motion.resample import resample
    from semoco_motion.retarget import DEFAULT_BVH_MAP, import_bvh

    path = Path(args.file)
    if path.suffix.lower() != ".bvh":
        raise MotionInputError(
            f"{path}: import reads .bvh files (AMASS and corpora: `semoco-motion corpus build`)"
        )
    motion, report = import_bvh(path, args.map, scale=args.scale)
    if report is not None:
        print(
            f"retargeted {path.name} to SOMA77 with map {args.map or DEFAULT_BVH_MAP!r}: mean bone-direction "
            f"error {report.mean_bone_direction_error_deg:.2f} deg over {len(report.mapped_joints)} mapped joints"
        )
    elif args.map is None:
        print(f"read {path.name} as SOMA77 (its joints are SOMA77's): not retargeted")
    if args.raw:
        motion = resample(motion, args.fps)
    else:
        motion, _ = standardize(motion, args.fps)
    save_motion(motion, args.out)
    print(
        f"wrote {args.out}: {motion.num_frames} frames at {motion.fps:g} fps, skeleton {motion.skeleton.name}"
    )
    return 0


def _cmd_export_bvh(args: argparse.Namespace) -> int:
    from semoco_motion.io.bvh import write_bvh
    from semoco_motion.io.npz import load_motion

    motion = load_motion(args.file)
    write_bvh(motion, args.out, order=args.order)
    print(
        f"wrote {args.out}: {motion.num_frames} frames, {motion.skeleton.num_joints} joints, order {args.order}"
    )
    return 0


def _cmd_export_hml263(args: argparse.Namespace) -> int:
    import numpy as np

    from semoco_motion.atomic import atomic_path
    from semoco_motion.io import hml263

    path = Path(args.file)
    if path.suffix.lower() == ".npz":
        from semoco_motion.io.npz import load_motion

        joints = hml263.soma77_motion_to_smpl22(load_motion(path))
    elif path.suffix.lower() == ".npy":
        try:
            joints = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise MotionInputError(f"{path}: not a readable .npy array ({e})") from None
        joints = hml263.resample_positions(joints, args.fps, str(path))
    else:
        raise MotionInputError(
            f"{path}: export-hml263 reads a motion .npz or SMPL-22 positions [T, 22, 3] .npy"
        )
    reference = None
    if args.reference is not None:
        reference = np.load(args.reference, allow_pickle=False)
        if reference.shape != (22, 3):
            raise MotionInputError(
                f"{args.reference}: reference offsets must be [22, 3], got {reference.shape}"
            )
    features, _ = hml263.positions_to_hml263(joints, reference, str(path))
    with atomic_path(args.out, suffix=".npy") as tmp:
        np.save(tmp, features.astype(np.float32))
    print(f"wrote {args.out}: HumanML3D features {tuple(features.shape)} at {hml263.FPS:g} fps")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from semoco_motion.io.npz import load_motion
    from semoco_motion.render import render_motions

    motions = [load_motion(f) for f in args.files]
    for m, label in zip(motions, args.labels or [], strict=False):
        m.source = label
    out = render_motions(motions, args.out, title=args.title, max_frames=args.max_frames)
    print(f"wrote {out}")
    return 0


def motion_info(path: str | Path) -> dict:
    """Frames, fps, seconds, skeleton and UMR feature dimension of a motion file."""
    from semoco_motion.io.npz import load_motion
    from semoco_motion.umr import UMRLayout

    m = load_motion(path)
    try:
        dim = UMRLayout.for_skeleton(m.skeleton).dim
    except MotionInputError:
        dim = None  # a skeleton without built-in key/contact joints has no default layout
    return {
        "file": str(path),
        "frames": m.num_frames,
        "fps": m.fps,
        "seconds": round(m.seconds, 4),
        "skeleton": m.skeleton.name,
        "joints": m.skeleton.num_joints,
        "feature_dim": dim,
        "captions": m.captions,
        "source": m.source,
    }


def _cmd_info(args: argparse.Namespace) -> int:
    info = motion_info(args.file)
    if args.json:
        print(json.dumps(info, indent=1))
    else:
        for k, v in info.items():
            print(f"{k:12s} {v}")
    return 0


def _cmd_umr_encode(args: argparse.Namespace) -> int:
    import numpy as np

    from semoco_motion.atomic import atomic_path
    from semoco_motion.canonical import standardize
    from semoco_motion.io.npz import load_motion
    from semoco_motion.umr import encode_umr

    motion, _ = standardize(load_motion(args.file))
    clip = encode_umr(motion)
    with atomic_path(args.out, suffix=".npz") as tmp:
        np.savez(
            tmp,
            format=np.array("semoco-umr/1"),
            skeleton=np.array(motion.skeleton.name),
            records=clip.records.numpy(),
            anchor=clip.anchor.numpy(),
            fps=np.array(clip.fps),
        )
    print(f"wrote {args.out}: records {tuple(clip.records.shape)}, anchor {tuple(clip.anchor.shape)}")
    return 0


def _cmd_umr_decode(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from semoco_motion.io.npz import save_motion
    from semoco_motion.skeleton import get_skeleton
    from semoco_motion.umr import materialize_motion

    path = Path(args.file)
    try:
        with np.load(path, allow_pickle=False) as z:
            records, anchor = torch.from_numpy(z["records"]), torch.from_numpy(z["anchor"])
            skeleton, fps = get_skeleton(str(z["skeleton"])), float(z["fps"])
    except (OSError, KeyError, ValueError) as e:
        raise MotionInputError(f"{path}: not a semoco-umr/1 file ({e})") from None
    try:
        motion = materialize_motion(records, anchor, skeleton, fps)
    except MotionInputError as e:
        raise MotionInputError(f"{path}: {e}") from None
    motion.source = path.name
    save_motion(motion, args.out)
    print(f"wrote {args.out}: {motion.num_frames} frames")
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    from semoco_motion.viewer.app import MotionViewer, serve_forever
    from semoco_motion.viewer.clips import load_clip

    clips = [load_clip(f) for f in args.files]
    viewer = MotionViewer(clips, args.host, args.port)
    print(f"semoco-motion view: {len(clips)} clip(s) at {viewer.url}  (Ctrl-C stops)", flush=True)
    serve_forever(viewer)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="semoco-motion", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("import", help="BVH -> SOMA77 motion .npz (retargeted, 50 fps, canonical)")
    s.add_argument("file", help="input .bvh")
    s.add_argument("--out", required=True, help="output motion .npz")
    s.add_argument(
        "--map",
        default=None,
        help="joint map: cmu, lafan1, mixamo, boxing, bandai, a JSON file, or none (keep the file's skeleton); "
        "default: a file with SOMA77's joints (our own BVH) as it is, any other with cmu",
    )
    s.add_argument("--scale", type=float, default=1.0, help="file units -> metres before retargeting")
    s.add_argument("--fps", type=float, default=50.0, help="output frame rate")
    s.add_argument("--raw", action="store_true", help="resample only; keep the world placement")
    s.set_defaults(func=_cmd_import)

    s = sub.add_parser("export-bvh", help="motion .npz -> BVH")
    s.add_argument("file")
    s.add_argument("--out", required=True)
    s.add_argument("--order", default="ZYX", help="Euler channel order of the written joints")
    s.set_defaults(func=_cmd_export_bvh)

    s = sub.add_parser(
        "export-hml263",
        help="motion .npz or SMPL-22 positions .npy -> HumanML3D's [T-1, 263] features at 20 fps (.npy)",
    )
    s.add_argument(
        "file", help="a SOMA77 motion .npz, or SMPL-22 joint positions [T, 22, 3] (.npy, metres, y up)"
    )
    s.add_argument("--out", required=True, help="output .npy, float32 [T-1, 263]")
    s.add_argument("--fps", type=float, default=20.0, help="frame rate of a .npy input (resampled to 20 fps)")
    s.add_argument(
        "--reference",
        default=None,
        help="[22, 3] rest offsets (.npy) of the reference skeleton, e.g. HumanML3D's; default SOMA77's SMPL-22",
    )
    s.set_defaults(func=_cmd_export_hml263)

    s = sub.add_parser("render", help="motion .npz files -> GIF / MP4, side by side")
    s.add_argument("files", nargs="+")
    s.add_argument("--out", required=True, help=".gif or .mp4")
    s.add_argument("--title", default=None)
    s.add_argument("--labels", nargs="*", help="one label per file (default: the file's source)")
    s.add_argument("--max-frames", type=int, default=None)
    s.set_defaults(func=_cmd_render)

    s = sub.add_parser("info", help="frames, fps, seconds, skeleton, feature dim of a motion .npz")
    s.add_argument("file")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_cmd_info)

    umr = sub.add_parser("umr", help="UMR records: encode a motion, materialise records back").add_subparsers(
        dest="umr_command", required=True
    )
    s = umr.add_parser("encode", help="motion .npz -> records [N-1, D] + anchor (.npz)")
    s.add_argument("file")
    s.add_argument("--out", required=True)
    s.set_defaults(func=_cmd_umr_encode)
    s = umr.add_parser("decode", help="records + anchor (.npz) -> motion .npz")
    s.add_argument("file")
    s.add_argument("--out", required=True)
    s.set_defaults(func=_cmd_umr_decode)

    s = sub.add_parser(
        "view",
        help="play motion .npz / .bvh files side by side in 3D in the browser (needs the [viewer] extra)",
        description="Serves a local web page (printed URL) that plays the clips side by side on a floor grid: "
        "play/pause, speed, timeline, caption and source per clip, camera following the root or fixed.",
    )
    s.add_argument("files", nargs="+", help="motion .npz or .bvh files")
    s.add_argument("--host", default="127.0.0.1", help="interface to listen on (default: loopback only)")
    s.add_argument("--port", type=int, default=8080)
    s.set_defaults(func=_cmd_view)

    _add_optional_commands(sub)
    return p


def _add_optional_commands(sub: argparse._SubParsersAction) -> None:
    """Corpus, text and retrieval commands live with their modules."""
    from semoco_motion.corpus.cli import add_corpus_commands
    from semoco_motion.retrieval.cli import add_retrieval_commands
    from semoco_motion.text.cli import add_text_commands

    add_corpus_commands(sub)
    add_text_commands(sub)
    add_retrieval_commands(sub)


def _run(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


def main(argv: list[str] | None = None) -> int:
    """The console script: user errors exit 2 with one line (:func:`semoco_motion.errors.run_cli`)."""
    return run_cli("semoco-motion", _run, argv)


if __name__ == "__main__":
    sys.exit(main())
