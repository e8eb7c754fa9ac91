"""Evaluating an exported model on a DiLiGenT folder with ONNX Runtime, beside least squares.

    python3 -m mtpscnn.evaluate --model weights/mtpscnn.onnx \
        --folder ../shared/data/diligent-ball --json runs/eval.json

For each light set (all lights; 16 spread over the directions) it reports the mean angular
error (DiLiGenT's: mean over mask pixels of each pixel's angle), the median and the
fractions under 10 and 20 degrees for: the CNN in one pass over the whole set, the CNN run
on interleaved subsets of `--subset` images in canonical order with the normals averaged
(only where the set is larger than the subset), and least squares (Woodham, grey values
of the intensity-normalised frames, no shadow handling). The network sees the mask's
bounding box grown by the receptive radius, so every object pixel gets what the whole
frame would give it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort

from .diligent import Folder, read_folder
from .preprocess import azimuth_order, preprocess, rms_v1


def spread_lights(lights: np.ndarray, k: int) -> np.ndarray:
    """`k` indices spread over the directions: farthest-point sampling from the light nearest
    the mean direction (greedy, deterministic; ties go to the lower index). Sorted."""
    l = np.asarray(lights, dtype=np.float64)
    if k >= len(l):
        return np.arange(len(l))
    mean = l.mean(axis=0)
    chosen = [int(np.argmax(l @ (mean / np.linalg.norm(mean))))]
    d = np.arccos(np.clip(l @ l[chosen[0]], -1, 1))
    while len(chosen) < k:
        j = int(np.argmax(d))
        chosen.append(j)
        d = np.minimum(d, np.arccos(np.clip(l @ l[j], -1, 1)))
    return np.sort(np.asarray(chosen))


def errors(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> dict:
    """DiLiGenT figures for ``[H, W, 3]`` unit normals over `mask`."""
    cos = np.clip(np.sum(pred * gt, axis=-1), -1.0, 1.0)[mask]
    ang = np.degrees(np.arccos(cos))
    return {"mean_deg": round(float(ang.mean()), 3), "median_deg": round(float(np.median(ang)), 3),
            "under_10": round(float((ang < 10).mean()), 4), "under_20": round(float((ang < 20).mean()), 4)}


def least_squares(frames: np.ndarray, lights: np.ndarray, intensities: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Woodham's least squares on grey values; ``[H, W, 3]`` unit normals, 0 off the mask."""
    grey = (frames / intensities[:, None, None, :]).mean(axis=-1)  # [Q, H, W]
    b = np.linalg.lstsq(lights.astype(np.float64), grey.reshape(len(lights), -1).astype(np.float64), rcond=None)[0]
    n = b.T.reshape(*mask.shape, 3)
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    return (n * mask[..., None]).astype(np.float32)


class Cnn:
    """An ONNX model run by ONNX Runtime on the CPU with a fixed number of threads."""

    def __init__(self, path: str | Path, threads: int = 2) -> None:
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
        card = Path(path).with_suffix(".json")
        self.card = json.loads(card.read_text()) if card.is_file() else {}
        self.radius = int(self.card.get("receptive_radius", 3))
        # contract v2 takes lights per pixel [B, Q, 3, H, W], v1 per image [B, Q, 3]
        ranks = {i.name: len(i.shape) for i in self.session.get_inputs()}
        self.pixel_lights = ranks.get("lights") == 5
        self.wants_prior = "prior" in ranks  # the mtpscnn-prior variant: least squares as input

    def run(self, images: np.ndarray, lights: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """One stack: ``images [Q, 3, H, W]`` (preprocessed, canonical order), distant
        ``lights [Q, 3]`` (or per pixel ``[Q, 3, H, W]`` for a v2 model), ``mask [H, W]``;
        returns ``[3, H, W]``."""
        h, w = mask.shape
        lights = np.asarray(lights, np.float32)
        distant = lights if lights.ndim == 2 else None
        if self.pixel_lights and lights.ndim == 2:
            lights = np.ascontiguousarray(np.broadcast_to(lights[:, :, None, None], (*lights.shape, h, w)))
        elif not self.pixel_lights and lights.ndim != 2:
            raise ValueError("a mtpscnn-onnx/1 model takes one light direction per image")
        feed = {"images": images[None], "lights": lights[None], "mask": mask[None, None].astype(np.float32)}
        if self.wants_prior:
            if distant is None:
                raise ValueError("the least-squares prior is computed here for distant lights only")
            frames = np.transpose(images, (0, 2, 3, 1))
            prior = least_squares(frames, distant, np.ones((len(frames), 3), np.float32), mask != 0)
            feed["prior"] = np.ascontiguousarray(np.transpose(prior, (2, 0, 1)))[None]
        return self.session.run(None, feed)[0][0]

    def normals(self, frames, lights, intensities, mask) -> np.ndarray:
        """One pass over all given frames: ``[H, W, 3]`` normals, 0 off the mask."""
        ys, xs = np.nonzero(mask)
        r = self.radius
        y0, y1 = max(ys.min() - r, 0), min(ys.max() + r + 1, mask.shape[0])
        x0, x1 = max(xs.min() - r, 0), min(xs.max() + r + 1, mask.shape[1])
        crop = (slice(y0, y1), slice(x0, x1))
        images, lts, _ = preprocess(frames[:, crop[0], crop[1]], lights, intensities, mask[crop])
        out = self.run(images, lts, mask[crop])
        n = np.zeros((*mask.shape, 3), np.float32)
        n[crop] = np.transpose(out, (1, 2, 0))
        return n * mask[..., None]

    def normals_subsets(self, frames, lights, intensities, mask, subset: int) -> np.ndarray:
        """Interleaved subsets of `subset` frames in canonical order, normals averaged."""
        order = azimuth_order(lights)
        parts = max(1, round(len(order) / subset))
        acc = np.zeros((*mask.shape, 3), np.float64)
        for p in range(parts):
            idx = order[p::parts]
            acc += self.normals(frames[idx], lights[idx], intensities[idx], mask)
        acc /= np.maximum(np.linalg.norm(acc, axis=-1, keepdims=True), 1e-12)
        return (acc * mask[..., None]).astype(np.float32)


def evaluate(model: str | Path, folder: Folder, sets: dict[str, np.ndarray], subset: int = 16, threads: int = 2) -> dict:
    cnn = Cnn(model, threads)
    out: dict = {}
    for name, idx in sets.items():
        f, l, e = folder.frames[idx], folder.lights[idx], folder.intensities[idx]
        row: dict = {"lights": int(len(idx))}
        t = time.time()
        row["cnn"] = errors(cnn.normals(f, l, e, folder.mask), folder.normals, folder.mask)
        row["cnn"]["seconds"] = round(time.time() - t, 2)
        if len(idx) > subset:
            row[f"cnn_subsets_{subset}"] = errors(cnn.normals_subsets(f, l, e, folder.mask, subset),
                                                  folder.normals, folder.mask)
        row["least_squares"] = errors(least_squares(f, l, e, folder.mask), folder.normals, folder.mask)
        out[name] = row
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python3 -m mtpscnn.evaluate", description=__doc__.split("\n")[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--folder", required=True, help="DiLiGenT-layout folder with Normal_gt.npy")
    ap.add_argument("--cache", default=None, help="folder for decoded frames (speeds up reruns)")
    ap.add_argument("--subset", type=int, default=16)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--sets", default="all,16", help="light sets: all and/or 16 (comma-separated)")
    ap.add_argument("--json", default=None, help="write the figures here")
    a = ap.parse_args(argv)
    wanted = a.sets.split(",")
    spread = spread_lights(np.loadtxt(Path(a.folder) / "light_directions.txt").reshape(-1, 3), 16)
    # Only the 16 frames are decoded when only the 16-light set is asked for.
    folder = read_folder(a.folder, a.cache, only=None if "all" in wanted else spread)
    if folder.normals is None:
        raise SystemExit(f"{a.folder}: no Normal_gt.npy")
    q = len(folder.lights)
    sets = {}
    if "all" in wanted:
        sets[f"all_{q}"] = np.arange(q)
    if "16" in wanted:
        sets["spread_16"] = spread if "all" in wanted else np.arange(16)
    res = {"object": Path(a.folder).name, "spread_16_indices": spread.tolist(),
           "results": evaluate(a.model, folder, sets, a.subset, a.threads)}
    text = json.dumps(res, indent=2)
    print(text)
    if a.json:
        Path(a.json).write_text(text + "\n")


if __name__ == "__main__":
    main()
