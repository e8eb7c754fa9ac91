"""ONNX export (contracts `mtpscnn-onnx/2` and /1, opset 17, dynamic B, Q, H, W) and the model card.

Command line::

    python3 -m mtpscnn.export --checkpoint runs/cpu/best.pt --out weights/mtpscnn.onnx
    python3 -m mtpscnn.export --random --profile untrained --out weights/mtpscnn.onnx

The card (``<name>.json`` beside ``<name>.onnx``) is built from the checkpoint's
configuration, training record and validation figures; ``--eval-json`` adds evaluation
figures (see `mtpscnn.evaluate`). The contract follows the configuration: v2 (circular
frame padding, per-pixel lights ``[B, Q, 3, H, W]``) for new models, v1 (zero padding,
``[B, Q, 3]``) for checkpoints written before v2.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import warnings
from pathlib import Path

import torch

from .net import CONTRACTS, MTPSCNN, PRIOR_CONTRACT, Config, count_parameters
from .preprocess import ORDER, PREPROCESS

CONTRACT = "mtpscnn-onnx/2"  # what new models export to
CONTRACT_V1 = "mtpscnn-onnx/1"  # older models (zero padding, [B, Q, 3] lights); the daemon still runs them
OPSET = 17
INPUTS = ("images", "lights", "mask")
OUTPUTS = ("normals",)
DYNAMIC_AXES = {
    "images": {0: "B", 1: "Q", 3: "H", 4: "W"},
    "lights": {0: "B", 1: "Q", 3: "H", 4: "W"},
    "mask": {0: "B", 2: "H", 3: "W"},
    "normals": {0: "B", 2: "H", 3: "W"},
}
DYNAMIC_AXES_V1 = {**DYNAMIC_AXES, "lights": {0: "B", 1: "Q"}}
#: The `mtpscnn-prior` variant: v2's inputs and a least-squares normal map.
INPUTS_PRIOR = INPUTS + ("prior",)
DYNAMIC_AXES_PRIOR = {**DYNAMIC_AXES, "prior": {0: "B", 2: "H", 3: "W"}}


def dynamic_axes(contract: str) -> dict:
    if contract == PRIOR_CONTRACT:
        return DYNAMIC_AXES_PRIOR
    if contract not in CONTRACTS:
        raise ValueError(f"unknown contract {contract!r}")
    return DYNAMIC_AXES if contract == CONTRACT else DYNAMIC_AXES_V1


def input_names(config: Config) -> tuple[str, ...]:
    return INPUTS_PRIOR if config.prior else INPUTS


def example_inputs(b: int = 1, q: int = 8, h: int = 16, w: int = 16, seed: int = 0, pixel: bool = True):
    """Random contract-shaped inputs ``(images, lights, mask)``.

    With `pixel` (contract v2) the lights are per pixel ``[B, Q, 3, H, W]``: near LEDs at
    random positions about 1.5 to 3 image widths above a plane, each pixel's direction toward
    each LED (so the direction varies across the image). Without, ``[B, Q, 3]``.
    """
    g = torch.Generator().manual_seed(seed)
    images = torch.rand(b, q, 3, h, w, generator=g)
    mask = (torch.rand(b, 1, h, w, generator=g) > 0.2).float()
    if pixel:
        s = float(max(h, w))
        led = torch.randn(b, q, 3, generator=g) * s
        led[..., 2] = (led[..., 2].abs() * 0.5 + 1.5 * s)
        ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
        point = torch.stack([xs - (w - 1) / 2, (h - 1) / 2 - ys, torch.zeros_like(xs)])  # x right, y up
        lights = led[..., None, None] - point  # [B, Q, 3, H, W]
        lights = lights / lights.norm(dim=2, keepdim=True)
    else:
        lights = torch.randn(b, q, 3, generator=g)
        lights[..., 2] = lights[..., 2].abs() + 0.2
        lights = lights / lights.norm(dim=-1, keepdim=True)
    return images * mask.unsqueeze(1), lights, mask


def model_inputs(model: MTPSCNN, b: int = 1, q: int = 8, h: int = 16, w: int = 16, seed: int = 0):
    """`example_inputs` in the layout of `model`'s contract (with a random unit ``prior``
    normal map facing the camera for the `mtpscnn-prior` variant)."""
    x = example_inputs(b, q, h, w, seed, pixel=model.config.lights == "pixel")
    if model.config.prior:
        g = torch.Generator().manual_seed(seed + 1)
        prior = torch.randn(b, 3, h, w, generator=g)
        prior[:, 2] = prior[:, 2].abs() + 0.5
        x = (*x, prior / prior.norm(dim=1, keepdim=True) * x[2])
    return x


def export_onnx(model: MTPSCNN, path: str | Path) -> Path:
    """Write `model` (in eval mode) to `path` as an opset-17 ONNX graph of its contract."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    was_training = model.training
    model.eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            model,
            model_inputs(model),
            str(path),
            dynamo=False,  # the TorchScript exporter: no onnxscript needed, plain ops
            opset_version=OPSET,
            input_names=list(input_names(model.config)),
            output_names=list(OUTPUTS),
            dynamic_axes=dynamic_axes(model.config.contract),
            do_constant_folding=True,
        )
    model.train(was_training)
    return path


def sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def make_card(
    model: MTPSCNN,
    onnx_path: str | Path,
    profile: str,
    training: dict | None = None,
    validation: dict | None = None,
    evaluation: dict | None = None,
) -> dict:
    """The model card of CONTRACT.md for an exported `model`."""
    cfg: Config = model.config
    card = {
        "contract": cfg.contract,
        "preprocess": PREPROCESS,
        "order": ORDER,
        "receptive_radius": cfg.receptive_radius,
        "config": cfg.card(),
        "parameters": count_parameters(model),
        "profile": profile,
        "training": training or {"data": "none", "samples": 0, "steps": 0, "batch": 0, "images": "", "wall_s": 0},
        "validation": validation or {"mean_angular_error_deg": None, "set": "none"},
    }
    if evaluation:
        card["evaluation"] = evaluation
    card["onnx_sha256"] = sha256(onnx_path)
    return card


def write_card(card: dict, onnx_path: str | Path) -> Path:
    """Write `card` as ``<name>.json`` beside `onnx_path`."""
    p = Path(onnx_path).with_suffix(".json")
    p.write_text(json.dumps(card, indent=2) + "\n")
    return p


def load_checkpoint(path: str | Path) -> tuple[MTPSCNN, dict]:
    """A model and the checkpoint's record (written by `mtpscnn.train`)."""
    ck = torch.load(path, map_location="cpu", weights_only=False)
    model = MTPSCNN(Config.from_card(ck["config"]))
    model.load_state_dict(ck["model"])
    return model.eval(), ck


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python3 -m mtpscnn.export", description=__doc__.split("\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="a checkpoint written by mtpscnn.train")
    src.add_argument("--random", action="store_true", help="random weights (for wiring tests)")
    ap.add_argument("--width", type=int, default=32, help="with --random")
    ap.add_argument("--v1", action="store_true", help="with --random: a mtpscnn-onnx/1 model")
    ap.add_argument("--profile", default=None, help="card's profile (default: the checkpoint's)")
    ap.add_argument("--eval-json", help="evaluation figures to put in the card")
    ap.add_argument("--training-note", help="a line on where the training data came from, for the card")
    ap.add_argument("--out", required=True, help="ONNX path; the card goes beside it")
    a = ap.parse_args(argv)
    if a.random:
        torch.manual_seed(0)
        model, training, validation, profile = MTPSCNN(Config.v1(width=a.width) if a.v1 else Config(width=a.width)).eval(), None, None, "untrained"
    else:
        model, ck = load_checkpoint(a.checkpoint)
        training, validation, profile = ck.get("training"), ck.get("validation"), ck.get("profile")
    evaluation = json.loads(Path(a.eval_json).read_text()) if a.eval_json else None
    if a.training_note and training is not None:
        training = {**training, "note": a.training_note}
    onnx_path = export_onnx(model, a.out)
    card = make_card(model, onnx_path, a.profile or profile, training, validation, evaluation)
    print(write_card(card, onnx_path))
    print(json.dumps(card, indent=2))


if __name__ == "__main__":
    main()
