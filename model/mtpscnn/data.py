"""rig-sim training data (`rig-sim-dataset/1`, CONTRACT.md): shards, batches, augmentation.

# Layout
- `Dataset`: every shard of one or more dataset folders (same Q and S), images
  memory-mapped (or moved whole to a device for GPU training).
- `Batcher`: random batches for training (random subset of images per batch, PS-FCN's
  rescale and crop, the eight flips/transpositions with the matching normal and light
  transforms) and fixed batches for validation; both end in `rms-v1` and `azimuth-v1`,
  done in torch, equal to `mtpscnn.preprocess` (a test compares them).
- `write_dataset`: writes shards in the contract format (tests and smoke runs; the real data
  comes from ``rig-sim dataset``).
- `lambertian_samples`: exact Lambertian blobs (tests; and the noise-free Lambertian check
  set, ``python3 -m mtpscnn.data lambertian --out DIR``, where least squares is exact on
  pixels that every light reaches).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .preprocess import AZIMUTH_TIE_RAD, RMS_EPS, azimuth_order

FORMAT = "rig-sim-dataset/1"


class DatasetError(ValueError):
    """A dataset folder that does not follow `rig-sim-dataset/1`."""


class Dataset:
    """All shards of one dataset folder, or of several (in the order given; same Q and S).

    Attributes (numpy, or torch on `device` after `to`): ``images [N, Q, 3, S, S]`` f16,
    ``intensities [N, Q, 3]``, ``lights [N, Q, 3]``, ``normals [N, 3, S, S]``,
    ``mask [N, S, S]``; ``meta`` is the first folder's ``dataset.json``, ``metas`` all of
    them, ``roots`` the folders and ``shards`` the shard folders in sample order.
    """

    def __init__(self, root: str | Path | list) -> None:
        roots = [Path(r) for r in root] if isinstance(root, (list, tuple)) else [Path(root)]
        if not roots:
            raise DatasetError("no dataset folder given")
        self.roots, self.root = roots, roots[0]
        self.metas, shards = [], []
        for r in roots:
            meta_path = r / "dataset.json"
            if not meta_path.is_file():
                raise DatasetError(f"{r}: no dataset.json (is this a rig-sim dataset folder?)")
            meta = json.loads(meta_path.read_text())
            if meta.get("format") != FORMAT:
                raise DatasetError(f"{meta_path}: format {meta.get('format')!r}, expected {FORMAT!r}")
            found = sorted(p for p in r.glob("shard-*") if p.is_dir())
            if not found:
                raise DatasetError(f"{r}: no shard-* folders")
            self.metas.append(meta)
            shards += found
        self.meta = self.metas[0]
        self.shards = shards
        self.root_label = " + ".join(str(r) for r in roots)
        parts: dict[str, list] = {k: [] for k in ("images", "intensities", "lights", "normals", "mask")}
        for sh in shards:
            for k in parts:
                f = sh / f"{k}.npy"
                if not f.is_file():
                    raise DatasetError(f"{sh}: missing {k}.npy")
                parts[k].append(np.load(f, mmap_mode="r" if k == "images" else None))
        self.shard_sizes = [len(a) for a in parts["images"]]
        self._images = parts["images"]
        self._starts = np.cumsum([0] + self.shard_sizes)
        self.intensities = np.concatenate(parts["intensities"]).astype(np.float32)
        self.lights = np.concatenate(parts["lights"]).astype(np.float32)
        self.normals = np.concatenate(parts["normals"]).astype(np.float32)
        self.mask = np.concatenate(parts["mask"]).astype(np.uint8)
        n, q = self.lights.shape[:2]
        s = self.normals.shape[-1]
        for a, sh in zip(self._images, shards):
            if a.ndim != 5 or a.shape[1:] != (q, 3, s, s):
                raise DatasetError(f"{sh}: images of shape {a.shape}, expected [N, {q}, 3, {s}, {s}] "
                                   "(several folders must have the same images per sample and size)")
        if self.intensities.shape != (n, q, 3) or self.normals.shape != (n, 3, s, s) or self.mask.shape != (n, s, s):
            raise DatasetError(f"{self.root_label}: arrays disagree on N, Q or S")
        self.n, self.q, self.s = n, q, s
        self._device_images: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.n

    def samples_info(self) -> list[dict]:
        """Every sample's entry of its shard's ``samples.json`` (shape, material, ...), in order."""
        out: list[dict] = []
        for sh in self.shards:
            f = sh / "samples.json"
            out += json.loads(f.read_text()) if f.is_file() else [{} for _ in range(len(np.load(sh / "mask.npy", mmap_mode="r")))]
        return out

    def images(self, idx: np.ndarray) -> np.ndarray:
        """Images of samples `idx` (f16, ``[len(idx), Q, 3, S, S]``), read from the shards."""
        out = np.empty((len(idx), self.q, 3, self.s, self.s), dtype=np.float16)
        shard = np.searchsorted(self._starts, idx, side="right") - 1
        for j, (i, sh) in enumerate(zip(idx, shard)):
            out[j] = self._images[sh][i - self._starts[sh]]
        return out

    def to(self, device: torch.device | str) -> "Dataset":
        """Keep everything on `device` as torch tensors (GPU training: no host copies per step)."""
        self._device_images = torch.from_numpy(np.concatenate([np.asarray(a) for a in self._images])).to(device)
        return self

    def batch(self, idx: np.ndarray, device) -> dict[str, torch.Tensor]:
        """Raw (unprocessed) samples `idx` as float32 tensors on `device`."""
        if self._device_images is not None:
            ti = torch.as_tensor(idx, device=self._device_images.device)
            images = self._device_images[ti].float()
        else:
            images = torch.from_numpy(self.images(idx)).to(device).float()
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a[idx])).to(device)  # noqa: E731
        return {"images": images, "intensities": t(self.intensities), "lights": t(self.lights),
                "normals": t(self.normals), "mask": t(self.mask).float()}


# ---------------------------------------------------------------- preprocessing in torch


def order_torch(lights: torch.Tensor) -> torch.Tensor:
    """`azimuth-v1` for a batch ``[B, Q, 3]``: indices ``[B, Q]`` (see `preprocess.azimuth_order`)."""
    phi = torch.atan2(lights[..., 1].double(), lights[..., 0].double())
    phi = torch.where(phi <= -math.pi, torch.full_like(phi, math.pi), phi)
    order = torch.argsort(phi, dim=1, stable=True)
    sorted_phi = torch.gather(phi, 1, order)
    ties = (sorted_phi[:, 1:] - sorted_phi[:, :-1] <= AZIMUTH_TIE_RAD).any(dim=1)
    for b in torch.nonzero(ties).flatten().tolist():  # rare: exact rule from the reference
        order[b] = torch.from_numpy(azimuth_order(lights[b].cpu().numpy())).to(order.device)
    return order


def rms_torch(images: torch.Tensor, intensities: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """`rms-v1` (no dark frame) for ``images [B, Q, 3, H, W]``, ``intensities [B, Q, 3]``, ``mask [B, H, W]``."""
    x = images.clamp_min(0.0) / intensities[..., None, None]
    x = x * (mask != 0)[:, None, None]
    s = x.square().mean(dim=(1, 2), keepdim=True).sqrt()
    good = s > RMS_EPS
    return torch.where(good, x / torch.where(good, s, torch.ones_like(s)), torch.zeros_like(x))


def pixel_lights(lights: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Distant lights ``[B, Q, 3]`` as the constant per-pixel map ``[B, Q, 3, H, W]`` (contract v2)."""
    return lights[..., None, None].expand(*lights.shape, h, w).contiguous()


def finish(images, intensities, lights, mask, normals) -> dict[str, torch.Tensor]:
    """Order by azimuth, apply rms-v1: the network's inputs and the target."""
    order = order_torch(lights)
    images = torch.gather(images, 1, order[:, :, None, None, None].expand_as(images))
    intensities = torch.gather(intensities, 1, order[:, :, None].expand_as(intensities))
    lights = torch.gather(lights, 1, order[:, :, None].expand_as(lights))
    m = (mask != 0).float()
    return {"images": rms_torch(images, intensities, m), "lights": lights, "mask": m[:, None],
            "normals": normals * m[:, None]}


# ---------------------------------------------------------------- augmentation


def dihedral(images, normals, mask, lights, code: int):
    """One of the eight flips/transpositions of a sample, with normals and lights to match.

    ``images [Q, 3, S, S]``, ``normals [3, S, S]``, ``mask [S, S]``, ``lights [Q, 3]``.
    Bit 0: mirror columns (x -> -x); bit 1: mirror rows (y -> -y, y points up); bit 2:
    transpose rows and columns, which maps (x, y) to (-y, -x).
    """
    lights = lights.clone()
    normals = normals.clone()
    if code & 1:
        images, normals, mask = images.flip(-1), normals.flip(-1), mask.flip(-1)
        normals[0] = -normals[0]
        lights[:, 0] = -lights[:, 0]
    if code & 2:
        images, normals, mask = images.flip(-2), normals.flip(-2), mask.flip(-2)
        normals[1] = -normals[1]
        lights[:, 1] = -lights[:, 1]
    if code & 4:
        images, normals, mask = images.transpose(-1, -2), normals.transpose(-1, -2), mask.transpose(-1, -2)
        normals = torch.stack([-normals[1], -normals[0], normals[2]])
        lights = torch.stack([-lights[:, 1], -lights[:, 0], lights[:, 2]], dim=1)
    return images, normals, mask, lights


def rescale(images, normals, mask, size: int):
    """PS-FCN's rescale: bilinear images and normals (renormalised), mask by threshold."""
    if size == images.shape[-1]:
        return images, normals, mask
    q = images.shape[0]
    s = images.shape[-1]
    aa = size < s
    images = F.interpolate(images.reshape(1, q * 3, s, s), size=(size, size), mode="bilinear",
                           align_corners=False, antialias=aa).reshape(q, 3, size, size)
    mask_f = F.interpolate(mask[None, None], size=(size, size), mode="bilinear", align_corners=False, antialias=aa)[0, 0]
    normals = F.interpolate(normals[None], size=(size, size), mode="bilinear", align_corners=False, antialias=aa)[0]
    mask = (mask_f > 0.5).float()
    normals = normals / normals.norm(dim=0, keepdim=True).clamp_min(1e-8) * mask
    return images, normals, mask


@dataclass
class Batcher:
    """Makes batches from a `Dataset`.

    Training batches: ``batch`` random samples; one image count ``q`` per batch drawn from
    ``[images_min, images_max]`` (capped at the dataset's Q; uniformly, or log-uniformly
    with ``images_dist="log"``) and a random subset of that many
    images per sample; rescale to a random size in ``[crop, S]`` and a random ``crop`` x
    ``crop`` crop (PS-FCN); a random flip/transposition. Then `finish`.
    """

    data: Dataset
    batch: int = 8
    images_min: int = 8
    images_max: int = 32
    crop: int = 32
    rescale: bool = True
    flips: bool = True
    images_dist: str = "uniform"
    device: str | torch.device = "cpu"
    seed: int = 0

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        if self.crop > self.data.s:
            raise ValueError(f"crop {self.crop} is larger than the dataset's samples ({self.data.s})")

    def image_counts(self) -> tuple[int, int]:
        hi = min(self.images_max, self.data.q)
        return min(self.images_min, hi), hi

    def train_batch(self) -> dict[str, torch.Tensor]:
        lo, hi = self.image_counts()
        if self.images_dist == "log":  # as many batches per octave of image counts
            q = int(np.floor(np.exp(self.rng.uniform(np.log(lo), np.log(hi + 1)))))
        else:
            q = int(self.rng.integers(lo, hi + 1))
        idx = np.sort(self.rng.choice(len(self.data), size=self.batch, replace=len(self.data) < self.batch))
        raw = self.data.batch(idx, self.device)
        out = {k: [] for k in ("images", "intensities", "lights", "mask", "normals")}
        for b in range(self.batch):
            sub = torch.as_tensor(np.sort(self.rng.choice(self.data.q, size=q, replace=False)), device=self.device)
            img, nrm, msk = raw["images"][b, sub], raw["normals"][b], raw["mask"][b]
            lig, ints = raw["lights"][b, sub], raw["intensities"][b, sub]
            if self.rescale and self.data.s > self.crop:
                img, nrm, msk = rescale(img, nrm, msk, int(self.rng.integers(self.crop, self.data.s + 1)))
            s = img.shape[-1]
            y0, x0 = (int(v) for v in self.rng.integers(0, s - self.crop + 1, size=2))
            sl = (slice(y0, y0 + self.crop), slice(x0, x0 + self.crop))
            img, nrm, msk = img[..., sl[0], sl[1]], nrm[..., sl[0], sl[1]], msk[sl[0], sl[1]]
            if self.flips:
                img, nrm, msk, lig = dihedral(img, nrm, msk, lig, int(self.rng.integers(0, 8)))
            for k, v in zip(out, (img, ints, lig, msk, nrm)):
                out[k].append(v)
        return finish(*(torch.stack(out[k]) for k in ("images", "intensities", "lights", "mask", "normals")))

    def val_batches(self, images: int, batch: int = 16, seed: int = 1234):
        """Fixed validation batches: every sample, whole, with a seeded subset of `images` images."""
        rng = np.random.default_rng(seed)
        q = min(images, self.data.q)
        subs = [np.sort(rng.choice(self.data.q, size=q, replace=False)) for _ in range(len(self.data))]
        for start in range(0, len(self.data), batch):
            idx = np.arange(start, min(start + batch, len(self.data)))
            raw = self.data.batch(idx, self.device)
            sub = torch.as_tensor(np.stack([subs[i] for i in idx]), device=self.device)
            g = lambda a: torch.gather(a, 1, sub.view(*sub.shape, *([1] * (a.dim() - 2))).expand(-1, -1, *a.shape[2:]))  # noqa: E731
            yield finish(g(raw["images"]), g(raw["intensities"]), g(raw["lights"]), raw["mask"], raw["normals"])


# ---------------------------------------------------------------- writing (tests, smoke runs)


def write_dataset(root: str | Path, samples: dict[str, np.ndarray], shard_size: int = 1000, meta: dict | None = None) -> Path:
    """Write `samples` (the five arrays of the format) as a `rig-sim-dataset/1` folder."""
    root = Path(root)
    n, q = samples["lights"].shape[:2]
    s = samples["normals"].shape[-1]
    dtypes = {"images": np.float16, "intensities": np.float32, "lights": np.float32, "normals": np.float32, "mask": np.uint8}
    for i, start in enumerate(range(0, n, shard_size)):
        d = root / f"shard-{i:05d}"
        d.mkdir(parents=True, exist_ok=True)
        for k, dt in dtypes.items():
            np.save(d / f"{k}.npy", np.ascontiguousarray(samples[k][start:start + shard_size]).astype(dt))
        (d / "samples.json").write_text(json.dumps([{"shape": "blobby", "material": {"name": "lambertian", "class": "matte"}, "seed": j}
                                                    for j in range(start, min(n, start + shard_size))]))
    info = {"format": FORMAT, "samples": int(n), "images": int(q), "size": int(s)}
    info.update(meta or {})
    (root / "dataset.json").write_text(json.dumps(info, indent=2))
    return root


def lambertian_samples(n: int, q: int, s: int, seed: int = 0, polar_deg: tuple[float, float] | None = None,
                       intensity_spread: float = 0.4, relief: float = 0.25) -> dict[str, np.ndarray]:
    """Lambertian blobs under random distant lights (attached shadows only, no noise): exact,
    cheap data. Heights: four Gaussian bumps of amplitude up to `relief` x S. Lights: uniform
    in solid angle with ``cos(polar)`` in [0.2, 1] (to 78 deg), or over the polar range
    `polar_deg` (degrees); intensities 1 +- `intensity_spread`."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:s, 0:s].astype(np.float64)
    normals = np.zeros((n, 3, s, s), np.float32)
    mask = np.zeros((n, s, s), np.uint8)
    images = np.zeros((n, q, 3, s, s), np.float32)
    lights = np.zeros((n, q, 3), np.float32)
    ints = rng.uniform(1 - intensity_spread, 1 + intensity_spread, size=(n, q, 3)).astype(np.float32)
    cos_lo, cos_hi = (0.2, 1.0) if polar_deg is None else (math.cos(math.radians(polar_deg[1])), math.cos(math.radians(polar_deg[0])))
    for i in range(n):
        h = np.zeros((s, s))
        for _ in range(4):
            cx, cy, r, a = rng.uniform(0, s), rng.uniform(0, s), rng.uniform(s / 6, s / 2), rng.uniform(-1, 1) * s * relief
            h += a * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * r * r))
        gy, gx = np.gradient(h)  # rows go down: y = -row
        nrm = np.stack([-gx, gy, np.ones_like(h)])
        nrm /= np.linalg.norm(nrm, axis=0, keepdims=True)
        m = np.ones((s, s), bool)
        m[: rng.integers(0, s // 4), :] = False  # some background
        normals[i] = nrm * m
        mask[i] = m
        theta = np.arccos(rng.uniform(cos_lo, cos_hi, size=q))
        phi = rng.uniform(-math.pi, math.pi, size=q)
        lights[i] = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1)
        albedo = rng.uniform(0.2, 0.9, size=3)
        shade = np.maximum(np.einsum("qc,chw->qhw", lights[i], nrm), 0) * m
        images[i] = (shade[:, None] * albedo[None, :, None, None] * ints[i][:, :, None, None] * 0.8)
    return {"images": images, "intensities": ints, "lights": lights, "normals": normals, "mask": mask}


#: The Lambertian check set: DiLiGenT-like polar angles of the lights, and a relief whose
#: normals are tilted 35 deg on average (about 30 % of the pixels miss at least one of 16 lights).
CHECK_POLAR_DEG = (5.0, 55.0)
CHECK_RELIEF = 0.6


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(prog="python3 -m mtpscnn.data", description="Write synthetic dataset folders.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    lam = sub.add_parser("lambertian", help="the noise-free Lambertian check set (least squares is exact on fully lit pixels)")
    lam.add_argument("--out", required=True)
    lam.add_argument("--samples", type=int, default=100)
    lam.add_argument("--images", type=int, default=32)
    lam.add_argument("--size", type=int, default=48)
    lam.add_argument("--seed", type=int, default=11)
    lam.add_argument("--polar", type=float, nargs=2, default=list(CHECK_POLAR_DEG), metavar=("MIN", "MAX"))
    lam.add_argument("--relief", type=float, default=CHECK_RELIEF)
    a = ap.parse_args(argv)
    meta = {"generator": "mtpscnn.data lambertian", "seed": a.seed,
            "arguments": {"samples": a.samples, "images": a.images, "size": a.size, "polar_deg": a.polar,
                          "relief": a.relief, "noise": False, "shadows": "attached only"}}
    root = write_dataset(a.out, lambertian_samples(a.samples, a.images, a.size, a.seed, tuple(a.polar), relief=a.relief),
                         meta=meta)
    print(f"wrote {a.samples} Lambertian samples to {root}")


if __name__ == "__main__":
    main()
