"""Reading a BVH file onto SOMA77: as it is when it is already SOMA77, else through a joint map."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from semoco_motion.motion import Motion
from semoco_motion.retarget.maps import JointMap, get_joint_map
from semoco_motion.retarget.solver import RetargetReport, retarget_to_soma77
from semoco_motion.skeleton import soma77

if TYPE_CHECKING:
    from semoco_motion.io.bvh import BVHData

__all__ = ["DEFAULT_BVH_MAP", "import_bvh", "retarget_bvh", "soma77_as_is"]


#: The map for a BVH file when none is named and its joints are not SOMA77's.
DEFAULT_BVH_MAP = "cmu"


def soma77_as_is(data: BVHData) -> Motion | None:
    """A BVH file's motion on SOMA77 when its joints are SOMA77's by name and tree (a file that
    :func:`~semoco_motion.io.bvh.write_bvh` wrote), else None.

    Such a file is read as it is, not retargeted: retargeting SOMA77 onto itself
    would only add the solver's error. The one test of "is this our rig" for every
    BVH reader (:func:`import_bvh`, the corpus's ``bvh:DIR`` source).

    Raises:
        MotionInputError: SOMA77's joints, but an offset off by more than 0.1 mm
            (:func:`~semoco_motion.io.bvh.motion_on_skeleton`).
    """
    from semoco_motion.io.bvh import has_joints_of, motion_on_skeleton

    return motion_on_skeleton(data, soma77()) if has_joints_of(data, soma77()) else None


def retarget_bvh(
    data: BVHData, joint_map: JointMap | str | Path | Mapping[str, str]
) -> tuple[Motion, RetargetReport]:
    """A BVH file's motion retargeted onto SOMA77, its joints placed where its position channels put them.

    :meth:`~semoco_motion.io.bvh.BVHData.to_motion` keeps fixed offsets; a file that animates
    a translation below its root (Bandai-Namco-2 moves ``Hips`` under a fixed ``joint_Root``)
    hands the solver its true joint positions, so that the SOMA77 root travels as the source does.
    """
    positions = data.joints() if data.joint_translations is not None else None
    return retarget_to_soma77(data.to_motion(), joint_map, positions)


def import_bvh(
    path: str | Path, joint_map: str | Path | None = None, scale: float = 1.0
) -> tuple[Motion, RetargetReport | None]:
    """A BVH file as a motion, the map decided as ``semoco-motion import`` and ``semoco-generator predict`` do.

    Args:
        joint_map: ``None``: a file whose joints are SOMA77's by name and tree (one that
            :func:`~semoco_motion.io.bvh.write_bvh` wrote, e.g. a ``sample`` or ``predict``
            output) is read as SOMA77 as it is, any other is retargeted with
            :data:`DEFAULT_BVH_MAP`; ``"none"``: the file's own skeleton, not retargeted; else a
            map for :func:`get_joint_map` (a built-in name or a JSON file).
        scale: metres per file unit.

    Returns:
        ``(motion, the retarget report, or None when nothing was retargeted)``.
    """
    from semoco_motion.io.bvh import read_bvh_full

    data = read_bvh_full(path, scale)
    if joint_map is None and (as_is := soma77_as_is(data)) is not None:
        return as_is, None
    if joint_map == "none":
        return data.to_motion(), None
    return retarget_bvh(data, get_joint_map(joint_map or DEFAULT_BVH_MAP))
