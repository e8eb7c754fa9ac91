import json

import numpy as np
import onnxruntime as ort
import torch

from mtpscnn import train
from mtpscnn.data import Batcher, Dataset, lambertian_samples, write_dataset
from mtpscnn.export import INPUTS, export_onnx, load_checkpoint, make_card


def datasets(tmp_path):
    tr = write_dataset(tmp_path / "train", lambertian_samples(24, 12, 24, seed=1), shard_size=10)
    va = write_dataset(tmp_path / "val", lambertian_samples(6, 12, 24, seed=2))
    return str(tr), str(va)


def log(run):
    return [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]


def test_training_lowers_validation_error_and_writes_run(tmp_path):
    tr, va = datasets(tmp_path)
    run = tmp_path / "run"
    train.main(["--profile", "tiny", "--data", tr, "--val", va, "--run", str(run), "--steps", "30",
                "--epoch-steps", "10", "--width", "16", "--lr", "3e-3", "--no-progress", "--log-every", "5"])
    events = log(run)
    vals = [e["mean_angular_error_deg"] for e in events if e["event"] == "val"]
    steps = [e for e in events if e["event"] == "step"]
    assert events[0]["event"] == "start" and events[-1]["event"] == "end" and events[-1]["step"] == 30
    assert len(steps) == 6 and len(vals) == 3  # three epochs; the end adds none
    # Untrained output is ~ a constant direction; 30 steps on Lambertian blobs must do much better.
    model, ck = load_checkpoint(run / "best.pt")
    untrained = train.validate(train.MTPSCNN(model.config), Batcher(Dataset(va), crop=16), 8)
    assert min(vals) < 0.8 * untrained, (vals, untrained)
    assert ck["validation"]["mean_angular_error_deg"] == round(min(vals), 3)
    assert ck["training"]["steps"] == ck["state"]["step"] and ck["training"]["images"] == "4-8"
    # The checkpoint exports and runs in ONNX Runtime with the card's record.
    onnx_path = export_onnx(model, tmp_path / "m.onnx")
    card = make_card(model, onnx_path, ck["profile"], ck["training"], ck["validation"])
    assert card["profile"] == "tiny" and card["training"]["samples"] == 24
    b = next(Batcher(Dataset(va), crop=16).val_batches(8))
    out = ort.InferenceSession(str(onnx_path)).run(None, {k: b[k].numpy() for k in INPUTS})[0]
    with torch.no_grad():
        np.testing.assert_allclose(out, model(b["images"], b["lights"], b["mask"]).numpy(), atol=1e-5)


def test_resume_continues_from_the_last_checkpoint(tmp_path):
    tr, va = datasets(tmp_path)
    run = tmp_path / "run"
    common = ["--profile", "tiny", "--data", tr, "--val", va, "--run", str(run), "--no-progress",
              "--checkpoint-every", "4", "--log-every", "1", "--epoch-steps", "1000"]
    train.main(common + ["--steps", "8"])
    first = torch.load(run / "last.pt", weights_only=False)
    assert first["state"]["step"] == 8
    train.main(["--run", str(run), "--resume", "--steps", "12", "--no-progress"])
    events = log(run)
    assert [e["step"] for e in events if e["event"] == "step"] == list(range(1, 13))
    starts = [e for e in events if e["event"] == "start"]
    assert [s["resume_step"] for s in starts] == [0, 8]
    second = torch.load(run / "last.pt", weights_only=False)
    assert second["state"]["step"] == 12 and second["state"]["wall_s"] > first["state"]["wall_s"]
    assert not all(torch.equal(second["model"][k], first["model"][k]) for k in first["model"])


def test_no_mask_ablation_trains_a_maskless_model(tmp_path):
    tr, va = datasets(tmp_path)
    run = tmp_path / "run"
    train.main(["--profile", "tiny", "--data", tr, "--val", va, "--run", str(run), "--no-progress", "--no-mask",
                "--steps", "2"])
    model, ck = load_checkpoint(run / "last.pt")
    assert model.config.mask is False and ck["config"]["mask"] is False


def test_lr_follows_a_cosine_to_its_floor():
    p = train.PROFILES["cpu"]
    assert train.lr_at(p, 0.0) == p.lr
    assert abs(train.lr_at(p, 1.0) - p.lr * p.lr_final) < 1e-12
    assert train.lr_at(p, 0.3) > train.lr_at(p, 0.6)


def test_init_warm_starts_from_another_runs_weights(tmp_path):
    tr, va = datasets(tmp_path)
    common = ["--profile", "tiny", "--data", tr, "--val", va, "--no-progress", "--epoch-steps", "2"]
    train.main(common + ["--run", str(tmp_path / "a"), "--steps", "2", "--lr", "3e-2"])
    train.main(common + ["--run", str(tmp_path / "b"), "--steps", "1", "--lr", "1e-8",
                         "--init", str(tmp_path / "a" / "last.pt")])
    events = log(tmp_path / "b")
    assert events[0]["init"].endswith("last.pt") and events[0]["resume_step"] == 0
    a = torch.load(tmp_path / "a" / "last.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "b" / "last.pt", weights_only=False)
    assert b["state"]["step"] == 1  # a fresh schedule, not a's
    fresh = train.MTPSCNN(load_checkpoint(tmp_path / "a" / "last.pt")[0].config).state_dict()
    # b starts from a's weights (one step of 1e-8 away), not from a fresh initialisation.
    assert max((a[k] - b["model"][k]).abs().max().item() for k in a) < 1e-6
    assert max((a[k] - fresh[k]).abs().max().item() for k in a) > 1e-3
