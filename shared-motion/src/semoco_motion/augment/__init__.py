"""Data augmentation of UMR records and motions, applied by the corpus reader and the codec's data.

* :mod:`~semoco_motion.augment.heading`: a rotation of the whole clip about the vertical axis.
* :mod:`~semoco_motion.augment.mirror`: the left-right mirror image.
* :mod:`~semoco_motion.augment.pose_jitter`: small per-joint rotations of a window's poses.
"""
