"""The Lightning plumbing the codec's and the generator's trainings share.

* :mod:`~semoco_motion.train.schedule`: the warm-up + cosine learning rate and its AdamW.
* :mod:`~semoco_motion.train.resume`: exact resume (random states, data positions).
* :mod:`~semoco_motion.train.loop`: which steps log, which are never validated, validation loaders.
* :mod:`~semoco_motion.train.cli`: built-in configs, argument rewriting, the LightningCLI run.
* :mod:`~semoco_motion.train.console`: a package's console script (``fit`` / ``validate`` / the rest).
* :mod:`~semoco_motion.train.progress`: what a run prints (progress lines, no advertisements).
"""
