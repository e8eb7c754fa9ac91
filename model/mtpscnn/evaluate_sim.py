"""Comparing models and least squares on rig-sim dataset samples, by material class.

    python3 -m mtpscnn.evaluate_sim --dataset data/test-dark data/test-metal \
        --model masked=weights/mtpscnn.onnx --model no-mask=runs/nomask.onnx --images 16 64

Each sample is run whole with a fixed (seeded) subset of ``--images`` of its images, through
ONNX Runtime exactly as the daemon would run it (rms-v1, azimuth-v1, the mask). The error of
a class is the mean angular error over all object pixels of its samples (degrees).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from .data import Dataset
from .evaluate import Cnn, least_squares
from .preprocess import preprocess


def evaluate_dataset(models: dict[str, Cnn], ds: Dataset, images: int, seed: int = 7) -> dict:
    classes = [m.get("material", {}).get("class", "?") for m in ds.samples_info()]
    rng = np.random.default_rng(seed)
    q = min(images, ds.q)
    sums: dict = defaultdict(lambda: defaultdict(float))
    counts: dict = defaultdict(int)
    for i in range(len(ds)):
        sub = np.sort(rng.choice(ds.q, size=q, replace=False))
        frames = np.transpose(ds.images(np.array([i]))[0][sub].astype(np.float32), (0, 2, 3, 1))
        lights, ints, mask = ds.lights[i][sub], ds.intensities[i][sub], ds.mask[i] > 0
        gt = np.transpose(ds.normals[i], (1, 2, 0))
        preds = {"least_squares": least_squares(frames, lights, ints, mask)}
        images_, lts, _ = preprocess(frames, lights, ints, mask)
        for name, cnn in models.items():
            preds[name] = np.transpose(cnn.run(images_, lts, mask), (1, 2, 0))
        n = int(mask.sum())
        for c in (classes[i], "all"):
            counts[c] += n
            for name, p in preds.items():
                cos = np.clip(np.sum(p * gt, axis=-1), -1, 1)[mask]
                sums[c][name] += float(np.degrees(np.arccos(cos)).sum())
    return {c: {name: round(s / counts[c], 3) for name, s in d.items()} | {"pixels": counts[c]}
            for c, d in sums.items()}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python3 -m mtpscnn.evaluate_sim", description=__doc__.split("\n")[0])
    ap.add_argument("--dataset", nargs="+", required=True)
    ap.add_argument("--model", action="append", required=True, help="NAME=PATH.onnx")
    ap.add_argument("--images", type=int, nargs="+", default=[16])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    models = {}
    for spec in a.model:
        name, _, path = spec.partition("=")
        models[name] = Cnn(path, a.threads)
    res = {}
    for d in a.dataset:
        ds = Dataset(d)
        res[Path(d).name] = {f"images_{q}": evaluate_dataset(models, ds, q) for q in a.images}
    text = json.dumps(res, indent=2)
    print(text)
    if a.json:
        Path(a.json).write_text(text + "\n")


if __name__ == "__main__":
    main()
