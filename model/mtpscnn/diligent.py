"""Reading a DiLiGenT-layout folder (as ``rig-diligent`` writes and reads it) with numpy alone."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .png import read_png


@dataclass
class Folder:
    """Frames ``[Q, H, W, 3]`` (f32, full scale 1.0), lights and intensities ``[Q, 3]``,
    mask ``[H, W]`` bool, the ground-truth normals ``[H, W, 3]`` if present, frame names."""

    frames: np.ndarray
    lights: np.ndarray
    intensities: np.ndarray
    mask: np.ndarray
    normals: np.ndarray | None
    names: list[str]


def read_folder(root: str | Path, cache: str | Path | None = None, only: np.ndarray | None = None) -> Folder:
    """Read a DiLiGenT folder; with `cache`, keep the decoded frames in an ``.npy`` there;
    with `only`, read just those frames (by index)."""
    root = Path(root)
    names = (root / "filenames.txt").read_text().split()
    lights = np.loadtxt(root / "light_directions.txt", dtype=np.float32).reshape(-1, 3)
    ints = np.loadtxt(root / "light_intensities.txt", dtype=np.float32).reshape(-1, 3)
    if not (len(names) == len(lights) == len(ints)):
        raise ValueError(f"{root}: {len(names)} frames, {len(lights)} lights, {len(ints)} intensities")
    if only is not None:
        only = np.asarray(only)
        names, lights, ints, cache = [names[i] for i in only], lights[only], ints[only], None
    cached = Path(cache) / f"{root.name}-frames.npy" if cache else None
    if cached is not None and cached.is_file():
        frames = np.load(cached)
    else:
        frames = np.stack([_frame(root / n) for n in names])
        if cached is not None:
            cached.parent.mkdir(parents=True, exist_ok=True)
            np.save(cached, frames)
    mask = read_png(root / "mask.png")[..., 0] > 0
    gt = root / "Normal_gt.npy"
    normals = np.load(gt).astype(np.float32) if gt.is_file() else None
    return Folder(frames, lights, ints, mask, normals, names)


def _frame(path: Path) -> np.ndarray:
    px = read_png(path)
    scale = 65535.0 if px.dtype == np.uint16 else 255.0
    px = px[..., :3] if px.shape[-1] >= 3 else np.repeat(px[..., :1], 3, axis=-1)
    return px.astype(np.float32) / scale
