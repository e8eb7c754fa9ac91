"""Training MT-PS-CNN on rig-sim dataset shards.

    python3 -m mtpscnn.train --profile cpu --data data/train --val data/val --run runs/cpu
    python3 -m mtpscnn.train --run runs/cpu --resume          # continue where it stopped

Each run folder holds ``last.pt`` (every checkpoint interval and at each validation),
``best.pt`` (lowest validation error so far), ``log.jsonl`` (one JSON object per line: the
run's arguments, training steps, validations, the end) and ``args.json``. The learning rate
follows a cosine from ``lr`` to ``lr * lr_final`` over the run's progress, which is the larger
of steps done / ``steps`` and wall time / ``minutes``: a run stopped by its time budget still
ends with a decayed rate. Loss: 1 - cos over object pixels. Validation: mean angular error
(degrees, over object pixels) on every sample of the held-out set, whole, with a fixed
subset of ``val_images`` images, once per epoch (``len(train) / batch`` steps).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from .data import Batcher, Dataset
from .net import MTPSCNN, Config, count_parameters


@dataclass
class Profile:
    """A training recipe: network configuration and schedule."""

    width: int
    batch: int
    images_min: int
    images_max: int
    crop: int
    steps: int
    minutes: float
    lr: float = 1e-3
    lr_final: float = 0.05
    dropout: float = 0.2
    val_images: int = 16
    m: int = 5
    n: int = 3
    k: int = 3
    l: int = 3  # noqa: E741
    images_dist: str = "uniform"
    threads: int = 2
    amp: bool = False


PROFILES = {
    # Two shared CPU cores, about an hour (see README.md for the measured step time).
    # Width 16 (11.6K parameters): narrow layers are memory-bound on CPUs, and every halving of
    # the width roughly halves the step time. No dropout: too few steps to need it.
    "cpu": Profile(width=16, batch=8, images_min=8, images_max=64, crop=32, steps=1200, minutes=90.0,
                   lr=2e-3, dropout=0.0, val_images=16, images_dist="log"),
    # The paper's network and recipe (batch 32, 32 images, 32x32 crops) on one GPU, ~6 minutes.
    "paper": Profile(width=128, batch=32, images_min=16, images_max=32, crop=32, steps=100_000, minutes=6.0,
                     lr=1e-3, dropout=0.2, val_images=32, threads=16, amp=True),
    # Seconds: end-to-end checks of the machinery.
    "tiny": Profile(width=8, batch=4, images_min=4, images_max=8, crop=16, steps=6, minutes=5.0,
                    lr=1e-3, dropout=0.2, val_images=8),
}


def angular_error_deg(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> tuple[float, int]:
    """Sum of per-pixel angular errors (degrees) over object pixels, and their count."""
    cos = (pred * gt).sum(dim=1).clamp(-1.0, 1.0)
    m = mask[:, 0] > 0
    return float(torch.rad2deg(torch.acos(cos[m])).double().sum()), int(m.sum())


def cosine_loss(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    m = mask[:, 0]
    return ((1.0 - (pred * gt).sum(dim=1)) * m).sum() / m.sum().clamp_min(1.0)


@torch.no_grad()
def validate(model: MTPSCNN, batcher: Batcher, images: int, amp: bool = False) -> float:
    """Mean angular error in degrees over every object pixel of the validation set."""
    was = model.training
    model.eval()
    total, count = 0.0, 0
    for b in batcher.val_batches(images):
        with torch.autocast(device_type=b["images"].device.type, dtype=torch.bfloat16, enabled=amp):
            pred = model(b["images"], b["lights"], b["mask"])
        pred = pred.float()
        pred = pred / pred.norm(dim=1, keepdim=True).clamp_min(1e-12)
        s, c = angular_error_deg(pred, b["normals"], b["mask"])
        total, count = total + s, count + c
    model.train(was)
    return total / max(count, 1)


class RunLog:
    """Appends JSON lines to ``log.jsonl``."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def write(self, **record) -> None:
        record.setdefault("time", time.time())
        with self.path.open("a") as f:
            f.write(json.dumps(record) + "\n")


def describe(ds: Dataset) -> str:
    """One line saying what a dataset is, from its ``dataset.json``."""
    m = ds.meta
    text = f"{m.get('generator', '?')} {m.get('format')}: {len(ds)} samples of {ds.q} images {ds.s}x{ds.s}, seed {m.get('seed', '?')}"
    if m.get("arguments"):
        text += f", arguments {json.dumps(m['arguments'], separators=(',', ':'))}"
    return text


def lr_at(p: Profile, progress: float) -> float:
    progress = min(max(progress, 0.0), 1.0)
    return p.lr * (p.lr_final + (1.0 - p.lr_final) * 0.5 * (1.0 + math.cos(math.pi * progress)))


def train(args: argparse.Namespace) -> dict:
    run = Path(args.run)
    run.mkdir(parents=True, exist_ok=True)
    last = run / "last.pt"
    if args.resume:
        if not last.is_file():
            raise SystemExit(f"{last}: nothing to resume")
        saved = json.loads((run / "args.json").read_text())
        for k in ("resume", "device", "no_progress"):
            saved.pop(k, None)
        vars(args).update({k: v for k, v in saved.items() if k not in args.explicit})
    (run / "args.json").write_text(json.dumps({k: v for k, v in vars(args).items() if k != "explicit"}, indent=2))

    prof = PROFILES[args.profile]
    prof = replace(prof, **{k: getattr(args, k) for k in ("width", "batch", "images_min", "images_max", "crop",
                                                           "steps", "minutes", "lr", "dropout", "val_images", "images_dist", "threads")
                            if getattr(args, k) is not None})
    device = torch.device(args.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    torch.set_num_threads(prof.threads if device.type == "cpu" else max(1, os.cpu_count() or 1))
    torch.set_flush_denormal(True)  # narrow CPU nets slowed by denormals otherwise
    amp = prof.amp and device.type == "cuda"
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True

    config = Config(width=prof.width, m=prof.m, n=prof.n, k=prof.k, l=prof.l, mask=not args.no_mask,
                    stage_order=args.stage_order, dropout=prof.dropout)
    torch.manual_seed(args.seed)
    model = MTPSCNN(config).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=prof.lr, betas=(0.9, 0.999))
    state = {"step": 0, "wall_s": 0.0, "best": float("inf"), "epoch": 0, "rng": None}
    if args.resume:
        ck = torch.load(last, map_location=device, weights_only=False)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        state.update(ck["state"])
    elif args.init:
        # Warm start: the weights of an earlier run, a fresh optimiser and learning-rate schedule.
        ck = torch.load(args.init, map_location=device, weights_only=False)
        model.load_state_dict(ck["model"])

    train_ds, val_ds = Dataset(args.data), Dataset(args.val)
    if device.type == "cuda":
        train_ds.to(device)
        val_ds.to(device)
    batcher = Batcher(train_ds, batch=prof.batch, images_min=prof.images_min, images_max=prof.images_max,
                      crop=prof.crop, images_dist=prof.images_dist, device=device, seed=args.seed + 1)
    if state["rng"] is not None:
        batcher.rng.bit_generator.state = state["rng"]
    val_batcher = Batcher(val_ds, batch=prof.batch, crop=min(prof.crop, val_ds.s), device=device)
    lo, hi = batcher.image_counts()
    epoch_steps = args.epoch_steps or max(1, math.ceil(len(train_ds) / prof.batch))
    log = RunLog(run / "log.jsonl")
    log.write(event="start", profile=args.profile, config=config.card(), parameters=count_parameters(model),
              profile_args=asdict(prof), data=str(args.data), train_samples=len(train_ds), val=str(args.val),
              val_samples=len(val_ds), device=str(device), resume_step=state["step"], epoch_steps=epoch_steps,
              init=args.init)

    def record() -> dict:
        return {
            "training": {"data": describe(train_ds), "dataset": Path(args.data).name,
                         "samples": len(train_ds), "steps": state["step"], "batch": prof.batch,
                         "images": f"{lo}-{hi}", "crop": prof.crop, "wall_s": round(state["wall_s"], 1),
                         "device": str(device)},
            "validation": {"mean_angular_error_deg": None if math.isinf(state["best"]) else round(state["best"], 3),
                           "set": f"{describe(val_ds)}; whole samples, {min(prof.val_images, val_ds.q)} images each"},
        }

    def save(path: Path) -> None:
        state["rng"] = batcher.rng.bit_generator.state
        tmp = path.with_suffix(".tmp")
        torch.save({"model": model.state_dict(), "optimizer": opt.state_dict(), "state": state,
                    "config": asdict(config), "profile": args.profile, **record()}, tmp)
        tmp.replace(path)  # a crash mid-write leaves the previous checkpoint intact

    model.train()
    bar = tqdm(total=prof.steps, initial=state["step"], disable=args.no_progress, dynamic_ncols=True)
    t_mark = time.time()
    wall0 = state["wall_s"]
    loss_avg = None
    stop = "steps"
    while state["step"] < prof.steps:
        wall = wall0 + time.time() - t_mark
        if wall >= prof.minutes * 60.0:
            stop = "time"
            break
        lr = lr_at(prof, max(state["step"] / prof.steps, wall / (prof.minutes * 60.0)))
        for g in opt.param_groups:
            g["lr"] = lr
        t0 = time.time()
        b = batcher.train_batch()
        with torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=amp):
            pred = model(b["images"], b["lights"], b["mask"])
        loss = cosine_loss(pred.float(), b["normals"], b["mask"])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        state["step"] += 1
        state["wall_s"] = wall0 + time.time() - t_mark
        lv = float(loss.detach())
        loss_avg = lv if loss_avg is None else 0.98 * loss_avg + 0.02 * lv
        bar.update(1)
        bar.set_postfix(loss=f"{loss_avg:.4f}", q=b["images"].shape[1], lr=f"{lr:.1e}")
        if state["step"] % args.log_every == 0:
            log.write(event="step", step=state["step"], loss=lv, loss_avg=loss_avg, lr=lr, images=b["images"].shape[1],
                      step_s=time.time() - t0, wall_s=state["wall_s"])
        if state["step"] % epoch_steps == 0:
            validate_and_save(model, val_batcher, prof, amp, state, log, save, run, bar, epoch_done=True)
        elif state["step"] % args.checkpoint_every == 0:
            save(last)
    bar.close()
    if state.get("val_step") != state["step"]:
        validate_and_save(model, val_batcher, prof, amp, state, log, save, run, None, epoch_done=False)
    log.write(event="end", reason=stop, step=state["step"], wall_s=state["wall_s"], best=state["best"])
    return record()


def validate_and_save(model, val_batcher, prof, amp, state, log, save, run, bar, epoch_done):
    err = validate(model, val_batcher, prof.val_images, amp)
    if epoch_done:
        state["epoch"] += 1
    state["val_step"] = state["step"]
    improved = err < state["best"]
    if improved:
        state["best"] = err
    log.write(event="val", step=state["step"], epoch=state["epoch"], mean_angular_error_deg=err,
              best=state["best"], wall_s=state["wall_s"])
    msg = f"step {state['step']} epoch {state['epoch']}: validation {err:.3f} deg (best {state['best']:.3f})"
    (bar.write if bar is not None else print)(msg)
    save(run / "last.pt")
    if improved:
        save(run / "best.pt")


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python3 -m mtpscnn.train", description="Train MT-PS-CNN on rig-sim shards.")
    ap.add_argument("--profile", choices=sorted(PROFILES), default="cpu")
    ap.add_argument("--data", help="training dataset folder (rig-sim dataset --out)")
    ap.add_argument("--val", help="held-out dataset folder (another seed)")
    ap.add_argument("--run", required=True, help="run folder: checkpoints and log")
    ap.add_argument("--resume", action="store_true", help="continue the run in --run")
    ap.add_argument("--init", help="start from this checkpoint's weights (fresh optimiser and schedule)")
    ap.add_argument("--no-mask", action="store_true", help="ablation: lighting map without the mask")
    ap.add_argument("--stage-order", default="T-IRFE-IAFE", choices=["T-IRFE-IAFE", "T-IAFE-IRFE", "M-IRFE-IAFE"])
    for k, t in (("width", int), ("batch", int), ("images_min", int), ("images_max", int), ("crop", int),
                 ("steps", int), ("minutes", float), ("lr", float), ("dropout", float), ("val_images", int),
                 ("images_dist", str), ("threads", int)):
        ap.add_argument("--" + k.replace("_", "-"), type=t, default=None, help="override the profile")
    ap.add_argument("--epoch-steps", type=int, default=None, help="steps between validations (default: one epoch)")
    ap.add_argument("--checkpoint-every", type=int, default=200)
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--device", default=None, help="cpu or cuda (default: cuda when present)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    words = argv if argv is not None else sys.argv[1:]
    args.explicit = {a.dest for a in ap._actions
                     if any(w == o or w.startswith(o + "=") for o in a.option_strings for w in words)}
    if not args.resume and (args.data is None or args.val is None):
        ap.error("--data and --val are needed (except with --resume)")
    return args


def main(argv: list[str] | None = None) -> None:
    rec = train(parse(argv))
    print(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()
