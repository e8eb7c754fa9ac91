"""Training MT-PS-CNN on rig-sim dataset shards.

    python3 -m mtpscnn.train --profile cpu32 --data data/train-a data/train-b --val data/val \
        --check data/check-lambertian --run runs/cpu32
    python3 -m mtpscnn.train --run runs/cpu32 --resume        # continue where it stopped

Each run folder holds ``last.pt`` (every ``--checkpoint-every`` steps, every
``--checkpoint-minutes`` and at each validation), ``best.pt`` (lowest validation error so
far), ``log.jsonl`` (one JSON object per line: the run's arguments, training steps,
validations, the end) and ``args.json``.

Schedule: a cosine from ``lr`` to ``lr * lr_final`` over the run's progress, the larger of
steps done / ``schedule_steps`` and (for profiles with a time budget) wall time / ``minutes``.
``schedule_steps`` is fixed when the run starts (the profile's ``steps`` unless
``--schedule-steps``) and kept in the checkpoint: ``--resume`` continues the same curve
whatever ``--steps`` or ``--session-minutes`` the later session is given.

Loss: the mean over object pixels of the angle between prediction and truth (``angular``,
radians, the cosine clamped to 1 - 1e-6) or 1 - cos (``cosine``, the paper's). Validation:
mean angular error (degrees, over object pixels) on every sample of the held-out set(s),
whole, with a fixed subset of ``val_images`` images, every ``--epoch-steps`` steps; each
``--check`` set is reported beside least squares, over all object pixels and over the pixels
that every chosen light reaches (where least squares is exact on noise-free Lambertian data).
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
    minutes: float | None  # time budget that also drives the schedule; None: steps only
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
    loss: str = "cosine"


LOSSES = ("angular", "cosine")
#: The angular loss clamps the cosine to this far from +-1 (acos has an infinite slope there).
ACOS_EPS = 1e-6

PROFILES = {
    # Two shared CPU cores, about an hour (see README.md for the measured step time).
    # Width 16 (11.6K parameters): narrow layers are memory-bound on CPUs, and every halving of
    # the width roughly halves the step time. No dropout: too few steps to need it.
    "cpu": Profile(width=16, batch=8, images_min=8, images_max=64, crop=32, steps=1200, minutes=90.0,
                   lr=2e-3, dropout=0.0, val_images=16, images_dist="log"),
    # The long CPU run (README.md, "Continuing the cpu32 run"): the paper's network at width 32
    # (45,635 parameters), 16 images per sample as inference uses, 32x32 crops of 48 px samples,
    # angular loss, one cosine over a fixed step budget that resumes keep, one thread. No
    # dropout: the paper uses it to imitate cast shadows, which the rig-sim data has rendered,
    # and 46K parameters on millions of augmented pixels have nothing to overfit.
    "cpu32": Profile(width=32, batch=16, images_min=16, images_max=16, crop=32, steps=200_000, minutes=None,
                     lr=1e-3, lr_final=0.05, dropout=0.0, val_images=16, threads=1, loss="angular"),
    # The paper's network and recipe (batch 32, 32 images, 32x32 crops) on one GPU, ~6 minutes.
    "paper": Profile(width=128, batch=32, images_min=16, images_max=32, crop=32, steps=100_000, minutes=6.0,
                     lr=1e-3, dropout=0.2, val_images=32, threads=16, amp=True),
    # Seconds: end-to-end checks of the machinery.
    "tiny": Profile(width=8, batch=4, images_min=4, images_max=8, crop=16, steps=6, minutes=5.0,
                    lr=1e-3, dropout=0.2, val_images=8, loss="angular"),
}


def angular_error_deg(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> tuple[float, int]:
    """Sum of per-pixel angular errors (degrees) over object pixels, and their count."""
    cos = (pred * gt).sum(dim=1).clamp(-1.0, 1.0)
    m = mask[:, 0] > 0
    return float(torch.rad2deg(torch.acos(cos[m])).double().sum()), int(m.sum())


def cosine_loss(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """1 - cos, mean over object pixels (the paper's loss)."""
    m = mask[:, 0]
    return ((1.0 - (pred * gt).sum(dim=1)) * m).sum() / m.sum().clamp_min(1.0)


def angular_loss(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean over object pixels of acos(cos) in radians, the cosine clamped to 1 - `ACOS_EPS`."""
    m = mask[:, 0]
    cos = (pred * gt).sum(dim=1).clamp(-1.0 + ACOS_EPS, 1.0 - ACOS_EPS)
    return (torch.acos(cos) * m).sum() / m.sum().clamp_min(1.0)


def batch_error_deg(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> float:
    """Mean angular error of a batch in degrees (what the progress bar shows)."""
    s, c = angular_error_deg(pred.detach().float(), gt, mask)
    return s / max(c, 1)


def least_squares_torch(images: torch.Tensor, lights: torch.Tensor) -> torch.Tensor:
    """Woodham's least squares on grey values of a finished batch: ``images [B, Q, 3, H, W]``
    (rms-v1 only rescales each pixel, which leaves the direction alone), distant
    ``lights [B, Q, 3]``; unit normals ``[B, 3, H, W]`` (0 where every image is 0)."""
    b, q, _, h, w = images.shape
    grey = images.mean(dim=2).reshape(b, q, h * w).double()
    n = torch.linalg.pinv(lights.double()) @ grey  # [B, 3, HW]
    n = n / n.norm(dim=1, keepdim=True).clamp_min(1e-12)
    return n.reshape(b, 3, h, w).float()


def lit_mask(normals: torch.Tensor, lights: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Object pixels that every light reaches (``n . l > 0`` for all images): ``[B, 1, H, W]``."""
    shade = torch.einsum("bqc,bchw->bqhw", lights, normals)
    return mask * (shade > 0).all(dim=1, keepdim=True).float()


def predict(model: MTPSCNN, b: dict) -> torch.Tensor:
    """The model on a finished batch (with the least-squares prior for `mtpscnn-prior`)."""
    if model.config.prior:
        prior = least_squares_torch(b["images"], b["lights"]) * b["mask"]
        return model(b["images"], b["lights"], b["mask"], prior)
    return model(b["images"], b["lights"], b["mask"])


@torch.no_grad()
def validate(model: MTPSCNN, batcher: Batcher, images: int, amp: bool = False) -> float:
    """Mean angular error in degrees over every object pixel of the validation set."""
    return validate_detail(model, batcher, images, amp)["net"]


@torch.no_grad()
def validate_detail(model: MTPSCNN, batcher: Batcher, images: int, amp: bool = False,
                    least_squares: bool = False) -> dict:
    """Mean angular errors (degrees): ``net`` over every object pixel; with `least_squares`
    also ``ls``, and both over the pixels that every light reaches (``net_lit``, ``ls_lit``,
    ``lit_fraction``)."""
    was = model.training
    model.eval()
    sums = {k: 0.0 for k in ("net", "ls", "net_lit", "ls_lit")}
    count, count_lit = 0, 0
    for b in batcher.val_batches(images):
        with torch.autocast(device_type=b["images"].device.type, dtype=torch.bfloat16, enabled=amp):
            pred = predict(model, b)
        pred = pred.float()
        pred = pred / pred.norm(dim=1, keepdim=True).clamp_min(1e-12)
        s, c = angular_error_deg(pred, b["normals"], b["mask"])
        sums["net"] += s
        count += c
        if least_squares:
            ls = least_squares_torch(b["images"], b["lights"])
            lit = lit_mask(b["normals"], b["lights"], b["mask"])
            sums["ls"] += angular_error_deg(ls, b["normals"], b["mask"])[0]
            s, c = angular_error_deg(pred, b["normals"], lit)
            sums["net_lit"] += s
            count_lit += c
            sums["ls_lit"] += angular_error_deg(ls, b["normals"], lit)[0]
    model.train(was)
    out = {"net": sums["net"] / max(count, 1), "pixels": count}
    if least_squares:
        out.update(ls=sums["ls"] / max(count, 1), net_lit=sums["net_lit"] / max(count_lit, 1),
                   ls_lit=sums["ls_lit"] / max(count_lit, 1), lit_fraction=count_lit / max(count, 1))
    return out


class RunLog:
    """Appends JSON lines to ``log.jsonl``."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def write(self, **record) -> None:
        record.setdefault("time", time.time())
        with self.path.open("a") as f:
            f.write(json.dumps(record) + "\n")


def describe(ds: Dataset) -> str:
    """What a dataset is, from its ``dataset.json`` (each folder's, joined by ``; ``)."""
    parts = []
    for root, m in zip(ds.roots, ds.metas):
        text = (f"{Path(root).name}: {m.get('generator', '?')} {m.get('format')}: {m.get('samples', '?')} samples "
                f"of {ds.q} images {ds.s}x{ds.s}, seed {m.get('seed', '?')}")
        if m.get("arguments"):
            text += f", arguments {json.dumps(m['arguments'], separators=(',', ':'))}"
        parts.append(text)
    return "; ".join(parts)


def lr_at(p: Profile, progress: float) -> float:
    """The learning rate at `progress` (0 to 1) of the run's cosine."""
    progress = min(max(progress, 0.0), 1.0)
    return p.lr * (p.lr_final + (1.0 - p.lr_final) * 0.5 * (1.0 + math.cos(math.pi * progress)))


def lr_of(p: Profile, state: dict) -> float:
    """The learning rate at the run's current step: the profile's cosine, or, once an anneal
    has begun (``--anneal-steps``), a cosine from the rate it began at down to the floor."""
    a = state.get("anneal")
    if not a:
        return lr_at(p, progress_of(p, state))
    prog = min(max((state["step"] - a["from_step"]) / max(a["steps"], 1), 0.0), 1.0)
    floor = p.lr * p.lr_final
    return floor + (a["lr"] - floor) * 0.5 * (1.0 + math.cos(math.pi * prog))


def progress_of(p: Profile, state: dict) -> float:
    """How far along the run's one schedule is: steps over the stored ``schedule_steps``, or
    wall time over the profile's ``minutes`` where it has a time budget, whichever is larger."""
    prog = state["step"] / max(state["schedule_steps"], 1)
    if p.minutes:
        prog = max(prog, state["wall_s"] / (p.minutes * 60.0))
    return prog


OVERRIDES = (("width", int), ("batch", int), ("images_min", int), ("images_max", int), ("crop", int),
             ("steps", int), ("minutes", float), ("lr", float), ("dropout", float), ("val_images", int),
             ("images_dist", str), ("threads", int), ("loss", str))


def train(args: argparse.Namespace) -> dict:
    run = Path(args.run)
    run.mkdir(parents=True, exist_ok=True)
    last = run / "last.pt"
    if args.resume:
        if not last.is_file():
            raise SystemExit(f"{last}: nothing to resume")
        saved = json.loads((run / "args.json").read_text())
        for k in ("resume", "device", "no_progress", "session_minutes", "anneal_steps"):
            saved.pop(k, None)
        vars(args).update({k: v for k, v in saved.items() if k not in args.explicit})
    (run / "args.json").write_text(json.dumps({k: v for k, v in vars(args).items() if k != "explicit"}, indent=2))

    prof = PROFILES[args.profile]
    prof = replace(prof, **{k: getattr(args, k) for k, _ in OVERRIDES if getattr(args, k, None) is not None})
    if prof.loss not in LOSSES:
        raise SystemExit(f"--loss must be one of {LOSSES}")
    device = torch.device(args.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    torch.set_num_threads(prof.threads if device.type == "cpu" else max(1, os.cpu_count() or 1))
    torch.set_flush_denormal(True)  # narrow CPU nets slowed by denormals otherwise
    amp = prof.amp and device.type == "cuda"
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True

    version = {} if args.contract == 2 else {"padding": "zeros", "lights": "frame"}
    config = Config(width=prof.width, m=prof.m, n=prof.n, k=prof.k, l=prof.l, mask=not args.no_mask,
                    stage_order=args.stage_order, dropout=prof.dropout, variant=args.variant, **version)
    torch.manual_seed(args.seed)
    model = MTPSCNN(config).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=prof.lr, betas=(0.9, 0.999))
    state = {"step": 0, "wall_s": 0.0, "best": float("inf"), "epoch": 0, "rng": None,
             "schedule_steps": args.schedule_steps or prof.steps}
    if args.resume:
        ck = torch.load(last, map_location=device, weights_only=False)
        config = Config.from_card(ck["config"])
        model = MTPSCNN(config).to(device)
        model.load_state_dict(ck["model"])
        opt = torch.optim.Adam(model.parameters(), lr=prof.lr, betas=(0.9, 0.999))
        opt.load_state_dict(ck["optimizer"])
        state.update(ck["state"])  # schedule_steps too: the curve does not restart
        if args.anneal_steps and not state.get("anneal"):
            # End the run early: from here the rate falls to the floor over anneal_steps.
            state["anneal"] = {"from_step": state["step"], "steps": args.anneal_steps,
                               "lr": lr_at(prof, progress_of(prof, state))}
        elif args.anneal_steps:
            # An anneal under way gets a new length; its start and starting rate stay.
            state["anneal"]["steps"] = args.anneal_steps
    elif args.init:
        # Warm start: the weights of an earlier run, a fresh optimiser and learning-rate schedule.
        ck = torch.load(args.init, map_location=device, weights_only=False)
        model.load_state_dict(ck["model"])

    train_ds, val_ds = Dataset(args.data), Dataset(args.val)
    # each validation folder on its own (and pooled over their pixels), then the checks
    val_parts = {Path(v).name: Dataset(v) for v in args.val} if len(args.val) > 1 else {Path(args.val[0]).name: val_ds}
    check_ds = {Path(c).name: Dataset(c) for c in (args.check or [])}
    if device.type == "cuda":
        for d in (train_ds, *val_parts.values(), *check_ds.values()):
            d.to(device)
    batcher = Batcher(train_ds, batch=prof.batch, images_min=prof.images_min, images_max=prof.images_max,
                      crop=prof.crop, images_dist=prof.images_dist, device=device, seed=args.seed + 1)
    if state["rng"] is not None:
        batcher.rng.bit_generator.state = state["rng"]
    val_batchers = {k: Batcher(d, batch=prof.batch, crop=min(prof.crop, d.s), device=device) for k, d in val_parts.items()}
    check_batchers = {k: Batcher(d, batch=prof.batch, crop=min(prof.crop, d.s), device=device) for k, d in check_ds.items()}
    lo, hi = batcher.image_counts()
    epoch_steps = args.epoch_steps or max(1, math.ceil(len(train_ds) / prof.batch))
    loss_fn = angular_loss if prof.loss == "angular" else cosine_loss
    log = RunLog(run / "log.jsonl")
    log.write(event="start", profile=args.profile, config=config.card(), contract=config.contract,
              parameters=count_parameters(model), profile_args=asdict(prof), data=[str(d) for d in train_ds.roots],
              train_samples=len(train_ds), val=[str(d) for d in val_ds.roots], val_samples=len(val_ds),
              check={k: len(d) for k, d in check_ds.items()}, device=str(device), resume_step=state["step"],
              schedule_steps=state["schedule_steps"], epoch_steps=epoch_steps, init=args.init)

    def record() -> dict:
        return {
            "training": {"data": describe(train_ds), "dataset": " + ".join(Path(r).name for r in train_ds.roots),
                         "samples": len(train_ds), "steps": state["step"], "batch": prof.batch,
                         "images": f"{lo}-{hi}", "crop": prof.crop, "loss": prof.loss,
                         "schedule_steps": state["schedule_steps"], "wall_s": round(state["wall_s"], 1),
                         **({"anneal": state["anneal"]} if state.get("anneal") else {}),
                         "device": str(device)},
            "validation": {"mean_angular_error_deg": None if math.isinf(state["best"]) else round(state["best"], 3),
                           "set": f"{describe(val_ds)}; whole samples, {min(prof.val_images, val_ds.q)} images each",
                           **({"least_squares_deg": state["val_least_squares"]} if "val_least_squares" in state else {}),
                           **({"parts": state["val_parts"]} if state.get("val_parts") else {}),
                           **({"checks": state["checks"]} if state.get("checks") else {})},
        }

    saved_at = [time.time()]

    def save(path: Path) -> None:
        state["rng"] = batcher.rng.bit_generator.state
        tmp = path.with_suffix(".tmp")
        torch.save({"model": model.state_dict(), "optimizer": opt.state_dict(), "state": state,
                    "config": asdict(config), "profile": args.profile, **record()}, tmp)
        tmp.replace(path)  # a crash mid-write leaves the previous checkpoint intact
        if path == last:
            saved_at[0] = time.time()

    def validate_and_save(bar, epoch_done: bool) -> None:
        parts = {k: validate_detail(model, b, prof.val_images, amp, least_squares=True) for k, b in val_batchers.items()}
        pixels = sum(v["pixels"] for v in parts.values())
        err = sum(v["net"] * v["pixels"] for v in parts.values()) / max(pixels, 1)
        err_ls = sum(v["ls"] * v["pixels"] for v in parts.values()) / max(pixels, 1)
        parts = {k: {kk: round(vv, 3) for kk, vv in v.items()} for k, v in parts.items()}
        checks = {k: {kk: round(v, 3) for kk, v in validate_detail(model, b, prof.val_images, amp, least_squares=True).items()}
                  for k, b in check_batchers.items()}
        if epoch_done:
            state["epoch"] += 1
        state["val_step"] = state["step"]
        improved = err < state["best"]
        if improved:
            state["best"] = err
            state["checks"] = checks
            state["val_parts"] = parts
            state["val_least_squares"] = round(err_ls, 3)
        log.write(event="val", step=state["step"], epoch=state["epoch"], mean_angular_error_deg=err,
                  least_squares_deg=err_ls, best=state["best"], parts=parts, checks=checks, wall_s=state["wall_s"])
        msg = (f"step {state['step']} epoch {state['epoch']}: validation {err:.3f} deg (best {state['best']:.3f}; "
               f"least squares {err_ls:.3f})")
        for k, c in parts.items():
            msg += f"; {k}: {c['net']:.2f} / {c['ls']:.2f}"
        for k, c in checks.items():
            msg += (f"; {k}: net {c['net']:.2f} / least squares {c['ls']:.2f} deg, fully lit pixels "
                    f"{c['net_lit']:.2f} / {c['ls_lit']:.2f}")
        (bar.write if bar is not None else print)(msg)
        save(last)
        if improved:
            save(run / "best.pt")

    model.train()
    tty = sys.stderr.isatty()
    bar = tqdm(total=prof.steps, initial=state["step"], disable=args.no_progress,
               dynamic_ncols=True, unit="step", mininterval=1.0 if tty else 30.0,
               bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}{postfix}]")
    t_mark = time.time()
    wall0 = state["wall_s"]
    loss_avg = None
    stop = "steps"
    stop_step = prof.steps
    if state.get("anneal"):
        stop_step = min(stop_step, state["anneal"]["from_step"] + state["anneal"]["steps"])
    while state["step"] < stop_step:
        wall = wall0 + time.time() - t_mark
        if prof.minutes and wall >= prof.minutes * 60.0:
            stop = "time"
            break
        if args.session_minutes is not None and time.time() - t_mark >= args.session_minutes * 60.0:
            stop = "session"
            break
        state["wall_s"] = wall
        lr = lr_of(prof, state)
        for g in opt.param_groups:
            g["lr"] = lr
        t0 = time.time()
        b = batcher.train_batch()
        with torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=amp):
            pred = predict(model, b)
        loss = loss_fn(pred.float(), b["normals"], b["mask"])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        state["step"] += 1
        state["wall_s"] = wall0 + time.time() - t_mark
        deg = batch_error_deg(pred, b["normals"], b["mask"])
        loss_avg = deg if loss_avg is None else 0.98 * loss_avg + 0.02 * deg
        bar.update(1)
        bar.set_postfix_str(f"loss {loss_avg:.2f} deg, lr {lr:.1e}, q {b['images'].shape[1]}", refresh=False)
        if state["step"] % args.log_every == 0:
            log.write(event="step", step=state["step"], loss=float(loss.detach()), loss_deg=deg, loss_avg_deg=loss_avg,
                      lr=lr, images=b["images"].shape[1], step_s=time.time() - t0, wall_s=state["wall_s"])
        if state["step"] % epoch_steps == 0:
            validate_and_save(bar, epoch_done=True)
        elif state["step"] % args.checkpoint_every == 0 or time.time() - saved_at[0] >= args.checkpoint_minutes * 60.0:
            save(last)
    bar.close()
    if state.get("val_step") != state["step"]:
        validate_and_save(None, epoch_done=False)
    log.write(event="end", reason=stop, step=state["step"], wall_s=state["wall_s"], best=state["best"])
    return record()


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python3 -m mtpscnn.train", description="Train MT-PS-CNN on rig-sim shards.")
    ap.add_argument("--profile", choices=sorted(PROFILES), default="cpu")
    ap.add_argument("--data", nargs="+", help="training dataset folder(s) (rig-sim dataset --out; same images and size)")
    ap.add_argument("--val", nargs="+", help="held-out dataset folder(s) (other seeds); picks best.pt")
    ap.add_argument("--check", nargs="*", default=None,
                    help="extra held-out sets reported beside least squares (e.g. the Lambertian check set)")
    ap.add_argument("--run", required=True, help="run folder: checkpoints and log")
    ap.add_argument("--resume", action="store_true", help="continue the run in --run (same schedule)")
    ap.add_argument("--init", help="start from this checkpoint's weights (fresh optimiser and schedule)")
    ap.add_argument("--contract", type=int, choices=(1, 2), default=2,
                    help="2: circular frame padding, per-pixel lights (default); 1: the older zero-padded net")
    ap.add_argument("--variant", default="mtpscnn", choices=["mtpscnn", "mtpscnn-prior"],
                    help="mtpscnn-prior: refine a least-squares normal map (residual head; not yet trained)")
    ap.add_argument("--no-mask", action="store_true", help="ablation: lighting map without the mask")
    ap.add_argument("--stage-order", default="T-IRFE-IAFE", choices=["T-IRFE-IAFE", "T-IAFE-IRFE", "M-IRFE-IAFE"])
    for k, t in OVERRIDES:
        ap.add_argument("--" + k.replace("_", "-"), type=t, default=None, help="override the profile")
    ap.add_argument("--schedule-steps", type=int, default=None,
                    help="length of the cosine in steps (default: the profile's steps); fixed for the run's life")
    ap.add_argument("--anneal-steps", type=int, default=None,
                    help="with --resume: end the run's schedule this many steps from now (cosine from the "
                         "current rate to the floor, then stop); kept in the checkpoint; given again "
                         "later, the anneal's new length from where it began")
    ap.add_argument("--session-minutes", type=float, default=None,
                    help="stop this session after so many minutes (the schedule is not affected)")
    ap.add_argument("--epoch-steps", type=int, default=None, help="steps between validations (default: one epoch)")
    ap.add_argument("--checkpoint-every", type=int, default=200, help="steps between last.pt writes")
    ap.add_argument("--checkpoint-minutes", type=float, default=5.0, help="and at least this often")
    ap.add_argument("--log-every", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--device", default=None, help="cpu or cuda (default: cuda when present)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    words = argv if argv is not None else sys.argv[1:]
    args.explicit = {a.dest for a in ap._actions
                     if any(w == o or w.startswith(o + "=") for o in a.option_strings for w in words)}
    if args.anneal_steps is not None and (not args.resume or args.anneal_steps < 1):
        ap.error("--anneal-steps needs --resume and a positive count")
    if not args.resume and (args.data is None or args.val is None):
        ap.error("--data and --val are needed (except with --resume)")
    return args


def main(argv: list[str] | None = None) -> None:
    rec = train(parse(argv))
    print(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()
