"""Validation error with the canonical frame order rotated: what circular padding buys.

    python3 -m mtpscnn.rotation --checkpoint runs/cpu32/best.pt /tmp/zeros/best.pt \
        --data data/cpu32/val-mixed data/cpu32/val-ring data/cpu32/val-clean --shifts 0 4 8 12

The frames of a stack in `azimuth-v1` order are a circle, and which frame comes first is an
accident of where azimuth -pi falls (turn the object or the rig, and it moves). Each sample
is run as `mtpscnn.train` validates it (whole, a seeded subset of ``--images`` images, in
canonical order), then with that order rotated by each shift: a network with circular
padding along the frames gives the same error at every shift, one with zero padding
(contract v1) does not. Prints one JSON object per checkpoint.
"""

from __future__ import annotations

import argparse
import json

import torch

from .data import Batcher, Dataset
from .export import load_checkpoint
from .train import angular_error_deg, predict


@torch.no_grad()
def rotated_errors(model, batcher: Batcher, images: int, shifts: list[int]) -> dict[int, float]:
    """Mean angular error (degrees, over every object pixel) for each shift of the frames."""
    sums = {s: 0.0 for s in shifts}
    count = 0
    for b in batcher.val_batches(images):
        for s in shifts:
            r = {k: (torch.roll(v, s, dims=1) if k in ("images", "lights") else v) for k, v in b.items()}
            pred = predict(model, r)
            pred = pred / pred.norm(dim=1, keepdim=True).clamp_min(1e-12)
            e, c = angular_error_deg(pred, r["normals"], r["mask"])
            sums[s] += e
        count += c
    return {s: sums[s] / max(count, 1) for s in shifts}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python3 -m mtpscnn.rotation", description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", nargs="+", required=True, help="checkpoints written by mtpscnn.train")
    ap.add_argument("--data", nargs="+", required=True, help="held-out dataset folder(s)")
    ap.add_argument("--images", type=int, default=16)
    ap.add_argument("--shifts", type=int, nargs="+", default=[0, 4, 8, 12])
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    ds = Dataset(a.data)
    batcher = Batcher(ds, batch=16, crop=ds.s)
    for path in a.checkpoint:
        model, ck = load_checkpoint(path)
        errors = rotated_errors(model, batcher, a.images, a.shifts)
        print(json.dumps({"checkpoint": path, "step": ck.get("state", {}).get("step"), "config": ck.get("config"),
                          "images": a.images, "errors_deg": {str(s): round(e, 3) for s, e in errors.items()}}))


if __name__ == "__main__":
    main()
