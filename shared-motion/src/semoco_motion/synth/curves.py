"""Time profiles and small rotation helpers for the synthesizer (numpy, float64).

All profiles map a normalised time ``s`` (any array shape) to a value; the
ones used for blending start and end with zero slope so that pieces joined
end to end stay C1. Rotations act on column vectors, ``[..., 3, 3]``.
"""

from __future__ import annotations

import numpy as np

FPS = 50.0
DT = 1.0 / FPS


# --- scalar profiles ------------------------------------------------------------------


def minjerk(s: np.ndarray | float) -> np.ndarray:
    """Minimum-jerk ramp 0 -> 1 on ``s`` in [0, 1] (clipped); zero velocity and acceleration at both ends."""
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def smoothstep(s: np.ndarray | float) -> np.ndarray:
    """Cubic ramp 0 -> 1 (zero velocity at both ends); faster off the mark than :func:`minjerk`."""
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def bump(s: np.ndarray | float, peak: float = 0.5) -> np.ndarray:
    """A 0 -> 1 -> 0 lobe on [0, 1] with its maximum at ``peak``; zero slope at both ends."""
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    # warp time so that the symmetric 16 u^2 (1-u)^2 lobe peaks at ``peak``
    gamma = np.log(0.5) / np.log(np.clip(peak, 0.05, 0.95))
    u = s**gamma
    return 16.0 * u * u * (1.0 - u) * (1.0 - u)


def window(t: np.ndarray, t0: float, t1: float, rise: float, fall: float | None = None) -> np.ndarray:
    """Envelope that ramps 0 -> 1 over ``[t0, t0 + rise]`` and 1 -> 0 over ``[t1 - fall, t1]`` (seconds)."""
    fall = rise if fall is None else fall
    up = minjerk((t - t0) / max(rise, 1e-6))
    down = 1.0 - minjerk((t - (t1 - fall)) / max(fall, 1e-6))
    return up * down


def keyframes(t: np.ndarray, times: list[float], values: np.ndarray | list) -> np.ndarray:
    """Piecewise minimum-jerk interpolation through keys (zero velocity at every key).

    Args:
        t: ``[N]`` query times (seconds); values before the first / after the last key hold.
        times: ``K`` increasing key times.
        values: ``[K, ...]`` key values.

    Returns:
        ``[N, ...]``.
    """
    times_a = np.asarray(times, dtype=np.float64)
    vals = np.asarray(values, dtype=np.float64)
    k = np.clip(np.searchsorted(times_a, t, side="right") - 1, 0, len(times_a) - 2)
    span = np.maximum(times_a[k + 1] - times_a[k], 1e-9)
    w = minjerk((t - times_a[k]) / span)
    w = w.reshape(w.shape + (1,) * (vals.ndim - 1))
    return vals[k] * (1.0 - w) + vals[k + 1] * w


def hermite(s: np.ndarray, p0: float, p1: float, m0: float, m1: float) -> np.ndarray:
    """Cubic Hermite on ``s`` in [0, 1] with end values ``p0, p1`` and end slopes ``m0, m1`` (per unit s)."""
    s = np.clip(s, 0.0, 1.0)
    s2, s3 = s * s, s * s * s
    return (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1


# --- signal filters -------------------------------------------------------------------


def gaussian_smooth(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Gaussian low-pass along axis 0 with edge-value padding (ends that are at rest stay put)."""
    if sigma_frames <= 0:
        return x.copy()
    r = int(np.ceil(3 * sigma_frames))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma_frames) ** 2)
    k /= k.sum()
    return _convolve_edge(x, k)


def upper_smooth(v: np.ndarray, radius: int) -> np.ndarray:
    """A smooth signal that is >= ``v`` everywhere: max filter then a Hann kernel of the same radius.

    Every output sample is a weighted mean of max-filtered values, and each of
    those is at least the input at the centre, so the result bounds ``v`` from
    above while removing its corners (used to lower the pelvis just enough).
    """
    if radius <= 0 or not np.any(v > 0):
        return v.copy()
    n = v.shape[0]
    padded = np.concatenate([np.full(radius, v[0]), v, np.full(radius, v[-1])])
    strided = np.lib.stride_tricks.sliding_window_view(padded, 2 * radius + 1)
    vmax = strided.max(axis=-1)[:n]
    k = np.hanning(2 * radius + 3)[1:-1]
    k /= k.sum()
    return _convolve_edge(vmax, k)


def _convolve_edge(x: np.ndarray, k: np.ndarray) -> np.ndarray:
    r = (len(k) - 1) // 2
    flat = x.reshape(x.shape[0], -1)
    out = np.empty_like(flat, dtype=np.float64)
    for c in range(flat.shape[1]):
        padded = np.concatenate([np.full(r, flat[0, c]), flat[:, c], np.full(r, flat[-1, c])])
        out[:, c] = np.convolve(padded, k, mode="valid")
    return out.reshape(x.shape)


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Angle(s) wrapped to (-pi, pi]."""
    return np.asarray(np.pi - np.mod(np.pi - np.asarray(a, dtype=np.float64), 2 * np.pi))


# --- rotations ------------------------------------------------------------------------


def rot_x(a: np.ndarray | float) -> np.ndarray:
    """``[...] -> [..., 3, 3]``; positive angles pitch +z towards -y (a forward bend)."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros((*a.shape, 3, 3))
    m[..., 0, 0] = 1.0
    m[..., 1, 1] = c
    m[..., 1, 2] = -s
    m[..., 2, 1] = s
    m[..., 2, 2] = c
    return m


def rot_y(a: np.ndarray | float) -> np.ndarray:
    """``[...] -> [..., 3, 3]``; positive angles turn +z towards +x (the character's left)."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros((*a.shape, 3, 3))
    m[..., 0, 0] = c
    m[..., 0, 2] = s
    m[..., 1, 1] = 1.0
    m[..., 2, 0] = -s
    m[..., 2, 2] = c
    return m


def rot_z(a: np.ndarray | float) -> np.ndarray:
    """``[...] -> [..., 3, 3]``; positive angles turn +x towards +y."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    m = np.zeros((*a.shape, 3, 3))
    m[..., 0, 0] = c
    m[..., 0, 1] = -s
    m[..., 1, 0] = s
    m[..., 1, 1] = c
    m[..., 2, 2] = 1.0
    return m


def euler_xzy(angles: np.ndarray) -> np.ndarray:
    """``[..., 3]`` (pitch about x, roll about z, twist about y) -> ``R_x R_z R_y``, ``[..., 3, 3]``."""
    return rot_x(angles[..., 0]) @ rot_z(angles[..., 1]) @ rot_y(angles[..., 2])


def normalize(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def frame_from_columns(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Stack three ``[..., 3]`` axes as matrix columns, ``[..., 3, 3]``."""
    return np.stack([x, y, z], axis=-1)


def apply(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R v`` for ``[..., 3, 3]`` and ``[..., 3]`` (broadcasting)."""
    return np.einsum("...ij,...j->...i", r, v)


def heading_vectors(heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World (x, z) forward and left unit vectors for yaw ``heading`` ``[...]``: two ``[..., 2]`` arrays."""
    s, c = np.sin(heading), np.cos(heading)
    return np.stack([s, c], axis=-1), np.stack([c, -s], axis=-1)
