"""semoco-motion: the SOMA77 skeleton, the UMR499 motion representation, and the
tools both halves of SeMoCo share."""

from semoco_motion.errors import MotionInputError
from semoco_motion.motion import Motion
from semoco_motion.skeleton import Skeleton, get_skeleton, smpl22, soma77

__all__ = ["Motion", "MotionInputError", "Skeleton", "get_skeleton", "smpl22", "soma77"]
__version__ = "0.1.0"
