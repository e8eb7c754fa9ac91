"""The contract's preprocessing `rms-v1` and canonical image order `azimuth-v1`.

Both are defined in CONTRACT.md; the daemon implements the same in Rust and compares with
the fixture in `fixtures/preprocess/` (written by `python3 -m mtpscnn.fixtures`).

Array layouts here: frames ``[Q, H, W, 3]`` (as the daemon's ``Stack`` holds them), dark
``[H, W, 3]``, intensities ``[Q, 3]``, lights ``[Q, 3]``, mask ``[H, W]`` (nonzero on the
object). The network wants ``[Q, 3, H, W]``; `preprocess` returns that.
"""

from __future__ import annotations

import math

import numpy as np

PREPROCESS = "rms-v1"
ORDER = "azimuth-v1"

#: Azimuths closer than this count as equal (then larger l_z first, then original index).
AZIMUTH_TIE_RAD = 1e-6
#: Pixels whose RMS is at most this stay zero.
RMS_EPS = 1e-8


def azimuth(lights: np.ndarray) -> np.ndarray:
    """``atan2(l_y, l_x)`` in ``(-pi, pi]`` (``-pi`` maps to ``pi``), as float64."""
    l = np.asarray(lights, dtype=np.float64)
    phi = np.arctan2(l[..., 1], l[..., 0])
    return np.where(phi <= -math.pi, math.pi, phi)


def azimuth_order(lights: np.ndarray) -> np.ndarray:
    """`azimuth-v1`: indices that put the frames in canonical order.

    Frames are sorted by azimuth ascending. Runs of frames whose consecutive sorted azimuths
    differ by at most `AZIMUTH_TIE_RAD` form a tie group (a total order, unlike a pairwise
    "within 1e-6" comparison); inside a group, larger ``l_z`` comes first, then the original
    index. Returns ``order`` such that ``lights[order]`` is canonical.
    """
    l = np.asarray(lights, dtype=np.float64).reshape(-1, 3)
    phi = azimuth(l)
    idx = np.arange(len(l))
    first = np.lexsort((idx, phi))  # by phi, then index (stable and deterministic)
    out: list[int] = []
    start = 0
    for i in range(1, len(first) + 1):
        if i == len(first) or phi[first[i]] - phi[first[i - 1]] > AZIMUTH_TIE_RAD:
            group = first[start:i]
            # larger l_z first, then original index
            group = sorted(group, key=lambda j: (-l[j, 2], j))
            out.extend(int(j) for j in group)
            start = i
    return np.asarray(out, dtype=np.int64)


def rms_v1(
    frames: np.ndarray,
    intensities: np.ndarray,
    mask: np.ndarray,
    dark: np.ndarray | None = None,
) -> np.ndarray:
    """`rms-v1` on frames ``[..., Q, H, W, 3]``; returns float32 of the same layout.

    1. subtract the dark frame and clamp at 0; 2. divide by the light's RGB intensity;
    3. zero outside the mask; 4. divide each pixel by its RMS over frames and channels
    (pixels with RMS <= 1e-8 stay 0). Leading batch axes are allowed.
    """
    x = np.asarray(frames, dtype=np.float32)
    if dark is not None:
        x = np.maximum(x - np.asarray(dark, dtype=np.float32)[..., None, :, :, :], 0.0)
    e = np.asarray(intensities, dtype=np.float32)
    x = x / e[..., :, None, None, :]
    m = np.asarray(mask) != 0
    x = x * m[..., None, :, :, None]
    s = np.sqrt(np.mean(np.square(x, dtype=np.float32), axis=(-4, -1), dtype=np.float32))
    s = s[..., None, :, :, None]
    good = s > RMS_EPS
    return np.where(good, x / np.where(good, s, 1.0), 0.0).astype(np.float32)


def preprocess(
    frames: np.ndarray,
    lights: np.ndarray,
    intensities: np.ndarray,
    mask: np.ndarray,
    dark: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What the daemon does before the network, for one stack.

    Returns ``(images [Q, 3, H, W], lights [Q, 3], order [Q])``: frames in canonical order
    after `rms-v1`, their light directions in the same order, and the order itself
    (``order[i]`` is the original index of canonical frame ``i``).
    """
    order = azimuth_order(lights)
    x = rms_v1(np.asarray(frames)[order], np.asarray(intensities)[order], mask, dark)
    images = np.ascontiguousarray(np.transpose(x, (0, 3, 1, 2)))
    return images, np.asarray(lights, dtype=np.float32)[order], order
