"""A local 3D motion viewer in the browser (optional extra: ``pip install ./shared-motion[viewer]``).

``semoco-motion view a.npz b.bvh ...`` serves a page on the loopback
interface (viser: its wheel ships the built web client, so the page loads
nothing from the network) that plays the clips side by side on a floor grid:
skeleton bones with the character's left red and right blue (the renderer's
colours, :data:`semoco_motion.render.SIDE_COLORS`), play/pause, speed, a
timeline to scrub, each clip's caption and source, and a camera that follows
the root or stays put. Clips may grow while they play
(:meth:`ViewClip.append`, used by ``semoco-generator serve`` to stream motion
as it is generated); playback waits at the last decoded frame of a clip that
is still growing, so it never outruns generation.

Modules: :mod:`~semoco_motion.viewer.clips` (what is shown),
:mod:`~semoco_motion.viewer.app` (the server, one session per browser tab).
"""

from semoco_motion.viewer.clips import ViewClip, load_clip

__all__ = ["ViewClip", "load_clip"]
