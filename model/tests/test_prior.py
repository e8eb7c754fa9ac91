"""The `mtpscnn-prior` variant: a least-squares normal map in, a residual head out."""

import json

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from mtpscnn import train
from mtpscnn.data import Dataset, lambertian_samples, write_dataset
from mtpscnn.evaluate import Cnn
from mtpscnn.evaluate_sim import evaluate_dataset
from mtpscnn.export import INPUTS_PRIOR, export_onnx, load_checkpoint, make_card, model_inputs, write_card
from mtpscnn.net import MTPSCNN, PRIOR_CONTRACT, Config, count_parameters

from test_export import ALLOWED_OPS_V2


def prior_model(width=8, seed=0, trained_head=True):
    torch.manual_seed(seed)
    model = MTPSCNN(Config(width=width, variant="mtpscnn-prior")).eval()
    if trained_head:  # as if trained: a correction that is not zero
        torch.nn.init.normal_(model.head[-1].weight, std=0.3)
        torch.nn.init.normal_(model.head[-1].bias, std=0.1)
    return model


def test_configuration_and_parameters():
    cfg = Config(width=32, variant="mtpscnn-prior")
    assert cfg.prior and cfg.contract == PRIOR_CONTRACT and cfg.card()["variant"] == "mtpscnn-prior"
    assert "variant" not in Config(width=32).card()  # the plain network's card is unchanged
    assert Config.from_card(cfg.card()) == Config(width=32, variant="mtpscnn-prior", dropout=0.2)
    # 3 more input channels in the first convolution, 3 more into the head
    assert count_parameters(MTPSCNN(cfg)) == count_parameters(MTPSCNN(Config(width=32))) + 3 * 32 + 3 * 32
    with pytest.raises(ValueError):
        Config.v1(variant="mtpscnn-prior")
    with pytest.raises(ValueError):
        Config(variant="something")


def test_untrained_correction_is_zero_so_the_output_is_the_prior():
    model = prior_model(trained_head=False)
    images, lights, mask, prior = model_inputs(model, 2, 6, 9, 7)
    with torch.no_grad():
        out = model(images, lights, mask, prior)
    torch.testing.assert_close(out, prior * mask, atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="prior"):
        model(images, lights, mask)


@pytest.mark.parametrize("q", [1, 2, 5])
def test_still_invariant_to_rotating_the_frames(q):
    model = prior_model(seed=q)
    images, lights, mask, prior = model_inputs(model, 1, q, 6, 6, seed=q)
    with torch.no_grad():
        base = model(images, lights, mask, prior)
        for k in range(1, q):
            torch.testing.assert_close(model(images.roll(k, 1), lights.roll(k, 1), mask, prior), base, atol=1e-6, rtol=0)
        assert (model(images, lights, mask, prior.flip(-1)) - base).abs().max() > 1e-3  # the prior matters


def test_export_has_the_prior_input_and_agrees_with_pytorch(tmp_path):
    model = prior_model(width=16)
    path = export_onnx(model, tmp_path / "p.onnx")
    g = onnx.load(str(path))
    onnx.checker.check_model(g)
    assert [i.name for i in g.graph.input] == list(INPUTS_PRIOR)
    dims = {i.name: [d.dim_param or d.dim_value for d in i.type.tensor_type.shape.dim] for i in g.graph.input}
    assert dims["prior"] == ["B", 3, "H", "W"] and dims["lights"] == ["B", "Q", 3, "H", "W"]
    assert {n.op_type for n in g.graph.node} <= ALLOWED_OPS_V2
    assert make_card(model, path, "untrained")["contract"] == PRIOR_CONTRACT
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for q, h, w in [(1, 5, 6), (2, 7, 7), (16, 12, 9)]:
        x = model_inputs(model, 1, q, h, w, seed=q)
        with torch.no_grad():
            want = model(*x).numpy()
        got = sess.run(None, dict(zip(INPUTS_PRIOR, (t.numpy() for t in x))))[0]
        np.testing.assert_allclose(got, want, atol=1e-5)


def test_untrained_prior_model_is_least_squares_in_training_and_through_onnx(tmp_path):
    # The diffuse case for free: before any learning the variant is exactly least squares.
    tr = write_dataset(tmp_path / "train", lambertian_samples(8, 12, 16, seed=1))
    check = write_dataset(tmp_path / "check", lambertian_samples(4, 12, 16, seed=2, polar_deg=(5, 55), relief=0.6))
    run = tmp_path / "run"
    train.main(["--profile", "tiny", "--variant", "mtpscnn-prior", "--data", str(tr), "--val", str(check),
                "--check", str(check), "--run", str(run), "--no-progress", "--steps", "1", "--lr", "1e-9",
                "--val-images", "12"])
    c = [e for e in (json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()) if e["event"] == "val"][-1]
    c = c["checks"]["check"]
    assert abs(c["net"] - c["ls"]) < 0.01 and c["ls_lit"] < 0.2
    model, ck = load_checkpoint(run / "last.pt")
    assert model.config.prior
    path = export_onnx(model, tmp_path / "p.onnx")
    write_card(make_card(model, path, "tiny"), path)
    res = evaluate_dataset({"cnn": Cnn(path, threads=1)}, Dataset(check), images=12)
    assert abs(res["all"]["cnn"] - res["all"]["least_squares"]) < 0.05
