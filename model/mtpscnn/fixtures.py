"""Writes the preprocessing fixture for the daemon's Rust test: ``python3 -m mtpscnn.fixtures``.

``fixtures/preprocess/``: inputs ``frames [Q,H,W,3] f32``, ``dark [H,W,3] f32``,
``intensities [Q,3] f32``, ``lights [Q,3] f32`` (original order), ``mask [H,W] u8``;
outputs ``expected_images [Q,3,H,W] f32`` (rms-v1 in azimuth-v1 order),
``expected_lights [Q,3] f32`` and ``order [Q] i64`` (``order[i]`` = original index of
canonical frame ``i``). The lights include an azimuth tie (broken by larger l_z), a light
at azimuth exactly -pi (counts as +pi), and a light straight above (azimuth 0). One object
pixel is darker than the dark frame in every frame, so it stays 0.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .preprocess import preprocess

Q, H, W = 7, 5, 6
DIR = Path(__file__).resolve().parents[1] / "fixtures" / "preprocess"


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def make() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(4)
    lights = _unit([
        [0.5, 0.5, 0.7],     # azimuth pi/4 ...
        [-0.6, -0.0, 0.8],   # azimuth -pi (l_y = -0.0) -> +pi, last
        [0.0, 0.0, 1.0],     # straight above: azimuth 0
        [0.3, -0.4, 0.87],
        [0.2, 0.2, 0.96],    # ... tie with frame 0 at pi/4, larger l_z: goes first
        [-0.5, 0.6, 0.62],
        [0.7, -0.1, 0.7],
    ]).astype(np.float32)
    lights[1, 1] = -0.0
    intensities = rng.uniform(0.5, 2.0, size=(Q, 3)).astype(np.float32)
    dark = rng.uniform(0.0, 0.05, size=(H, W, 3)).astype(np.float32)
    frames = (dark + rng.uniform(-0.02, 0.8, size=(Q, H, W, 3))).astype(np.float32)
    frames[:, 2, 3, :] = dark[2, 3, :] * 0.5  # below the dark frame everywhere -> stays 0
    mask = np.ones((H, W), dtype=np.uint8)
    mask[0, :2] = 0
    mask[4, 5] = 0
    images, sorted_lights, order = preprocess(frames, lights, intensities, mask, dark)
    return {
        "frames": frames, "dark": dark, "intensities": intensities, "lights": lights, "mask": mask,
        "expected_images": images, "expected_lights": sorted_lights, "order": order,
    }


def write(directory: Path = DIR) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    for name, a in make().items():
        np.save(directory / f"{name}.npy", a)
    return directory


if __name__ == "__main__":
    print(write())
