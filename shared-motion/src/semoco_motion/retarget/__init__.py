"""Retargeting an imported skeleton to SOMA77 through a joint-name map.

A joint map pairs SOMA77 joints with source joints (``{"LeftShin": "LeftLeg"}``).
Built in: ``cmu`` (CMU BVH conversion, 31 joints), ``lafan1`` (Ubisoft LAFAN1,
22 joints), ``mixamo`` (with or without the ``mixamorig:`` prefix, fingers
included), ``boxing`` (assimp's ``Boxing_Toes.bvh``) and ``bandai``
(Bandai-Namco-Research-Motiondataset-2, 21 joints); any other map loads from a JSON file ``{"SOMA77 name": "source name", ...}``.

The method is position based: the bones of SOMA77 are laid along the
source's posed bones, so the source rest pose matters only for calibrating
twist (LAFAN1's rest pose is not a T-pose at all):

1. Forward kinematics gives the source joint positions and global rotations.
2. ``scale`` (metres per source unit) is the SOMA77 leg length (thigh plus
   shin) over the source's, from the rest offsets; without mapped legs, the
   same ratio over every mapped bone. Leg length sets stride length, so the
   SOMA77 feet keep the source's steps; a vertical rest height would need an
   upright rest pose.
3. A *bone* is a mapped SOMA77 joint and its nearest mapped descendant; the
   unmapped joints between them stay at rest. Its SOMA77 rest vector must
   point along the source vector between the two matched source joints.
   Bones whose source joints coincide (CMU puts ``Neck`` and both
   ``Shoulder`` joints on ``Spine1``) have no direction and are left out.
4. SOMA77 joints are solved in topological order, as global rotations:

   * one bone (limbs, spine segments): the source joint's global rotation,
     carried into the SOMA77 frame by a constant per-joint calibration, then
     turned by the smallest rotation that lays the bone exactly on the source
     bone. The twist about the bone thus comes from the source (a head turn,
     a forearm roll), which positions cannot give. Where the source rotation
     does not follow the bone (more than 30 degrees off on average) the twist
     is that of the parent, or of the hip / shoulder line on spine and neck;
   * two or more bones (pelvis, chest, a hand with fingers): the
     least-squares rotation of Wahba's problem over the bone directions, with
     the hip / shoulder line added on the pelvis and spine when the source
     bones are parallel (Boxing's neck and collars). If the rest poses agree
     (below), pelvis, spine, neck and head take the source frame instead: the
     torso frames of two upright rest poses agree, and their bones differ by
     anatomy (CMU's hip joints sit 20 degrees forward of SOMA77's), not pose;
   * no bone (a LAFAN1 hand or head): the calibrated source rotation;
   * unmapped joints (fingers, face) keep the rest local rotation (identity).

   Calibration, per joint: for thighs, shins, upper arms and forearms, the
   knee / elbow bend plane, whose normal is the hinge axis in SOMA77's rest
   frame (+x for knees, -y / +y for the left / right elbow), weighted by how
   far the limb bends; this makes SOMA77 knees and elbows flex about their own
   axes whatever the source's convention (CMU's elbow axis is 30 degrees off).
   Otherwise, when the rest poses agree (mean angle between matched rest
   bones under 30 degrees: the T-poses of CMU, Mixamo, ``Boxing_Toes``), the
   rotation between the rest bones; otherwise the mean over the clip of the
   rotation from the source joint to the position-based solution. A joint
   without bones takes its nearest mapped ancestor's calibration.
5. The root translation is the matched source root position times ``scale``; where a
   BVH animates translations below its root (Bandai-Namco-2's ``Hips`` under a fixed
   ``joint_Root``), :func:`retarget_bvh` hands the solver the joints where the file's
   position channels put them, so the root travels as the source's does.

The source world must be y-up like SOMA77 (BVH files usually are).
"""

from semoco_motion.retarget.bvh import DEFAULT_BVH_MAP, import_bvh, retarget_bvh, soma77_as_is
from semoco_motion.retarget.maps import (
    BUILTIN_JOINT_MAPS,
    JointMap,
    get_joint_map,
    load_joint_map,
    save_joint_map,
)
from semoco_motion.retarget.solver import RetargetReport, retarget_to_soma77

__all__ = [
    "BUILTIN_JOINT_MAPS",
    "DEFAULT_BVH_MAP",
    "JointMap",
    "RetargetReport",
    "get_joint_map",
    "import_bvh",
    "load_joint_map",
    "retarget_bvh",
    "retarget_to_soma77",
    "save_joint_map",
    "soma77_as_is",
]
