import json
import math

import numpy as np
import onnxruntime as ort
import pytest
import torch

from mtpscnn import train
from mtpscnn.data import Batcher, Dataset, lambertian_samples, pixel_lights, write_dataset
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
    assert card["contract"] == "mtpscnn-onnx/2" and card["config"]["padding"] == "circular"
    b = next(Batcher(Dataset(va), crop=16).val_batches(8))
    feed = {k: b[k].numpy() for k in INPUTS} | {"lights": pixel_lights(b["lights"], 24, 24).numpy()}
    out = ort.InferenceSession(str(onnx_path)).run(None, feed)[0]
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


def test_cpu32_profile_is_the_long_cpu_recipe():
    p = train.PROFILES["cpu32"]
    assert (p.width, p.m, p.n, p.k, p.l, p.batch, p.images_min, p.images_max, p.crop) == (32, 5, 3, 3, 3, 16, 16, 16, 32)
    assert (p.lr, p.loss, p.threads, p.minutes) == (1e-3, "angular", 1, None) and p.steps >= 100_000
    # the schedule is steps only: a day's pause or a slow machine does not move it
    state = {"step": 1000, "wall_s": 1e9, "schedule_steps": p.steps}
    assert train.lr_at(p, train.progress_of(p, state)) == train.lr_at(p, 1000 / p.steps)


def test_angular_loss_is_the_mean_angle_and_has_finite_gradients():
    torch.manual_seed(0)
    gt = torch.nn.functional.normalize(torch.randn(2, 3, 5, 5), dim=1)
    pred = torch.nn.functional.normalize(gt + 0.3 * torch.randn(2, 3, 5, 5), dim=1)
    mask = (torch.rand(2, 1, 5, 5) > 0.3).float()
    want = torch.acos((pred * gt).sum(1).clamp(-1, 1))[mask[:, 0] > 0].mean()
    torch.testing.assert_close(train.angular_loss(pred, gt, mask), want, atol=1e-5, rtol=0)
    s, c = train.angular_error_deg(pred, gt, mask)
    assert abs(math.degrees(float(want)) - s / c) < 1e-3
    exact = gt.clone().requires_grad_(True)  # a perfect prediction: acos' slope is infinite at 1
    train.angular_loss(exact, gt, mask).backward()
    assert torch.isfinite(exact.grad).all()
    assert float(train.cosine_loss(gt, gt, mask)) == pytest.approx(0.0, abs=1e-6)


def lrs(run):
    return [(e["step"], e["lr"]) for e in log(run) if e["event"] == "step"]


def test_resume_keeps_the_one_schedule(tmp_path):
    # One run of 12 steps against 6 steps, then a resume (another day: other --steps and a
    # session limit) to 12: the same learning rates at every step, the cosine does not restart.
    tr, va = datasets(tmp_path)
    common = ["--profile", "tiny", "--data", tr, "--val", va, "--no-progress", "--log-every", "1",
              "--epoch-steps", "1000", "--schedule-steps", "20", "--minutes", "1000"]
    train.main(common + ["--run", str(tmp_path / "whole"), "--steps", "12"])
    train.main(common + ["--run", str(tmp_path / "parts"), "--steps", "6"])
    ck = torch.load(tmp_path / "parts" / "last.pt", weights_only=False)
    assert ck["state"]["schedule_steps"] == 20 and ck["training"]["schedule_steps"] == 20
    train.main(["--run", str(tmp_path / "parts"), "--resume", "--steps", "12", "--session-minutes", "60",
                "--no-progress"])
    whole, parts = lrs(tmp_path / "whole"), lrs(tmp_path / "parts")
    assert [s for s, _ in parts] == list(range(1, 13))
    np.testing.assert_allclose([lr for _, lr in parts], [lr for _, lr in whole], rtol=1e-12)
    p = train.PROFILES["tiny"]
    assert parts[-1][1] == pytest.approx(train.lr_at(p, 11 / 20))  # step 12 runs at progress 11/20
    assert log(tmp_path / "parts")[-1]["event"] == "end"


def test_session_minutes_stops_a_session_without_touching_the_schedule(tmp_path):
    tr, va = datasets(tmp_path)
    run = tmp_path / "run"
    train.main(["--profile", "tiny", "--data", tr, "--val", va, "--run", str(run), "--no-progress", "--steps", "50",
                "--session-minutes", "0", "--log-every", "1"])
    end = log(run)[-1]
    assert end["event"] == "end" and end["reason"] == "session" and end["step"] == 0


def test_check_sets_report_the_network_beside_least_squares(tmp_path):
    # The noise-free Lambertian check set: least squares is exact on pixels every light reaches
    # (up to the float16 storage), over all pixels it suffers from attached shadows.
    tr, va = datasets(tmp_path)
    check = write_dataset(tmp_path / "check", lambertian_samples(6, 16, 20, seed=9, polar_deg=(5, 55), relief=0.6))
    run = tmp_path / "run"
    train.main(["--profile", "tiny", "--data", tr, "--val", va, "--check", str(check), "--run", str(run),
                "--no-progress", "--steps", "2", "--val-images", "16"])
    vals = [e for e in log(run) if e["event"] == "val"]
    assert vals[-1]["least_squares_deg"] < 2 and set(vals[-1]["parts"]) == {"val"}
    c = vals[-1]["checks"]["check"]
    assert c["ls_lit"] < 0.2 and c["ls"] > c["ls_lit"] and 0.2 < c["lit_fraction"] < 1.0
    assert c["net"] > 5 * c["ls_lit"]  # two steps of training are not least squares
    ck = torch.load(run / "best.pt", weights_only=False)
    assert ck["validation"]["checks"]["check"]["ls_lit"] == c["ls_lit"]


def test_training_reads_several_dataset_folders(tmp_path):
    a = write_dataset(tmp_path / "a", lambertian_samples(5, 12, 24, seed=1))
    b = write_dataset(tmp_path / "b", lambertian_samples(7, 12, 24, seed=2), shard_size=3)
    ds = Dataset([a, b])
    assert len(ds) == 12 and len(ds.shards) == 4 and len(ds.samples_info()) == 12
    np.testing.assert_array_equal(ds.images(np.array([6]))[0], np.load(b / "shard-00000" / "images.npy")[1])
    _, va = datasets(tmp_path)
    run = tmp_path / "run"
    train.main(["--profile", "tiny", "--data", str(a), str(b), "--val", va, str(a), "--run", str(run), "--no-progress",
                "--steps", "2"])
    assert log(run)[0]["train_samples"] == 12
    v = [e for e in log(run) if e["event"] == "val"][-1]  # each validation folder, and pooled over pixels
    assert set(v["parts"]) == {"val", "a"}
    px = {k: p["pixels"] for k, p in v["parts"].items()}
    pooled = sum(p["net"] * px[k] for k, p in v["parts"].items()) / sum(px.values())
    assert abs(v["mean_angular_error_deg"] - pooled) < 0.01
    ck = torch.load(run / "last.pt", weights_only=False)
    assert ck["training"]["dataset"] == "a + b"


def test_cpu32_checkpoint_with_adam_state_is_small(tmp_path):
    # The run folder's resume files are committed: width 32 with Adam's moments well under 2 MB.
    model = train.MTPSCNN(train.Config(width=32))
    opt = torch.optim.Adam(model.parameters())
    model(*[torch.rand(1, 4, 3, 8, 8), torch.nn.functional.normalize(torch.rand(1, 4, 3), dim=-1),
            torch.ones(1, 1, 8, 8)]).sum().backward()
    opt.step()
    torch.save({"model": model.state_dict(), "optimizer": opt.state_dict()}, tmp_path / "c.pt")
    assert (tmp_path / "c.pt").stat().st_size < 1_000_000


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


def long_tiny_run(tmp_path, steps):
    """A tiny run of `steps` steps on a 1000-step schedule, in tmp_path/run."""
    tr, va = datasets(tmp_path)
    run = str(tmp_path / "run")
    train.main(["--profile", "tiny", "--data", tr, "--val", va, "--no-progress", "--log-every", "1",
                "--epoch-steps", "1000", "--schedule-steps", "1000", "--minutes", "1000", "--steps", str(steps),
                "--run", run])
    return run


def test_anneal_ends_a_resumed_run_on_a_cosine_to_the_floor(tmp_path):
    # A long schedule (1000 steps) resumed at step 4 with --anneal-steps 4: the rate falls from
    # where the long cosine was to the floor over 4 steps, training stops at step 8, and a later
    # resume keeps the anneal (nothing more to do).
    run = long_tiny_run(tmp_path, 4)
    train.main(["--run", run, "--resume", "--steps", "100", "--anneal-steps", "4", "--no-progress"])
    p = train.PROFILES["tiny"]
    steps = lrs(tmp_path / "run")
    assert [s for s, _ in steps] == list(range(1, 9))
    start = train.lr_at(p, 4 / 1000)
    annealed = [lr for s, lr in steps if s > 4]
    floor = p.lr * p.lr_final
    want = [floor + (start - floor) * 0.5 * (1 + math.cos(math.pi * k / 4)) for k in range(4)]
    np.testing.assert_allclose(annealed, want, rtol=1e-12)
    ck = torch.load(tmp_path / "run" / "last.pt", weights_only=False)
    assert ck["state"]["anneal"]["from_step"] == 4 and ck["training"]["anneal"]["steps"] == 4
    train.main(["--run", run, "--resume", "--steps", "100", "--no-progress"])
    assert [s for s, _ in lrs(tmp_path / "run")] == list(range(1, 9))


def test_a_second_anneal_steps_changes_the_length_from_where_it_began(tmp_path):
    run = long_tiny_run(tmp_path, 2)
    train.main(["--run", run, "--resume", "--steps", "100", "--anneal-steps", "10", "--session-minutes", "0",
                "--no-progress"])
    train.main(["--run", run, "--resume", "--steps", "100", "--anneal-steps", "4", "--no-progress"])
    ck = torch.load(tmp_path / "run" / "last.pt", weights_only=False)
    assert ck["state"]["anneal"]["from_step"] == 2 and ck["state"]["anneal"]["steps"] == 4
    assert ck["state"]["step"] == 6
