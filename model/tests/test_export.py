import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from mtpscnn.export import (CONTRACT, CONTRACT_V1, INPUTS, OPSET, OUTPUTS, export_onnx, load_checkpoint, make_card,
                            model_inputs, sha256)
from mtpscnn.net import MTPSCNN, Config

# What the graphs may contain: plain operators that tract-onnx runs. Circular padding along the
# frames is Slice + Concat (never Pad with mode "wrap"); v1's zero padding sits inside Conv.
ALLOWED_OPS_V2 = {"Conv", "LeakyRelu", "ReduceMax", "Mul", "Add", "Div", "Concat", "Slice", "Transpose",
                  "Unsqueeze", "ReduceL2", "Constant"}
ALLOWED_OPS_V1 = {"Conv", "LeakyRelu", "ReduceMax", "Mul", "Add", "Div", "Concat", "Transpose",
                  "Unsqueeze", "Pad", "ReduceL2", "Constant"}


@pytest.fixture(scope="module", params=[(2, True), (2, False), (1, True)], ids=["v2-mask", "v2-nomask", "v1-mask"])
def exported(request, tmp_path_factory):
    version, mask = request.param
    torch.manual_seed(0)
    cfg = Config(width=16, mask=mask) if version == 2 else Config.v1(width=16, mask=mask)
    model = MTPSCNN(cfg).eval()
    path = export_onnx(model, tmp_path_factory.mktemp("onnx") / "m.onnx")
    return model, path


def test_graph_follows_the_contract(exported):
    model, path = exported
    v2 = model.config.contract == CONTRACT
    g = onnx.load(str(path))
    onnx.checker.check_model(g)
    assert [o.version for o in g.opset_import if o.domain in ("", "ai.onnx")] == [OPSET]
    assert [i.name for i in g.graph.input] == list(INPUTS)
    assert [o.name for o in g.graph.output] == list(OUTPUTS)
    dims = {i.name: [d.dim_param or d.dim_value for d in i.type.tensor_type.shape.dim]
            for i in list(g.graph.input) + list(g.graph.output)}
    lights = ["B", "Q", 3, "H", "W"] if v2 else ["B", "Q", 3]
    assert dims == {"images": ["B", "Q", 3, "H", "W"], "lights": lights,
                    "mask": ["B", 1, "H", "W"], "normals": ["B", 3, "H", "W"]}
    ops = {n.op_type for n in g.graph.node}
    assert ops <= (ALLOWED_OPS_V2 if v2 else ALLOWED_OPS_V1), ops
    assert not any(n.op_type == "Pad" and any(a.name == "mode" and a.s == b"wrap" for a in n.attribute)
                   for n in g.graph.node)
    if v2:
        assert {"Slice", "Concat"} <= ops


@pytest.mark.parametrize("b,q,h,w", [(1, 8, 16, 16), (1, 1, 5, 9), (1, 2, 6, 6), (2, 3, 31, 7), (1, 4, 7, 5),
                                     (1, 5, 6, 8), (1, 32, 20, 24), (1, 96, 8, 8)])
def test_onnxruntime_agrees_with_pytorch(exported, b, q, h, w):
    model, path = exported
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    x = model_inputs(model, b, q, h, w, seed=q * 100 + h)
    with torch.no_grad():
        want = model(*x).numpy()
    got = sess.run(None, dict(zip(INPUTS, (t.numpy() for t in x))))[0]
    assert got.shape == (b, 3, h, w)
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_v2_per_pixel_lights_reach_the_graph(exported):
    # Near LEDs: the direction varies across the image, and the graph must use it per pixel.
    model, path = exported
    if model.config.contract != CONTRACT:
        pytest.skip("v1 takes one direction per image")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    images, lights, mask = (t.numpy() for t in model_inputs(model, 1, 6, 9, 9, seed=5))
    assert np.ptp(lights, axis=(3, 4)).max() > 0.05  # not a constant map
    const = np.ascontiguousarray(np.broadcast_to(lights[..., 4:5, 4:5], lights.shape))
    a = sess.run(None, {"images": images, "lights": lights, "mask": mask})[0]
    b = sess.run(None, {"images": images, "lights": const, "mask": mask})[0]
    assert np.abs(a - b).max() > 1e-5  # untrained outputs vary little; float error is ~1e-7
    with torch.no_grad():  # a constant map is the same as one direction per image in PyTorch
        want = model(torch.tensor(images), torch.tensor(const[..., 0, 0]), torch.tensor(mask)).numpy()
    np.testing.assert_allclose(b, want, atol=1e-5)


def test_card_carries_contract_hash_and_receptive_radius(exported):
    model, path = exported
    card = make_card(model, path, "untrained")
    assert card["onnx_sha256"] == sha256(path) and len(card["onnx_sha256"]) == 64
    assert card["receptive_radius"] == 3
    assert card["contract"] == model.config.contract and card["preprocess"] == "rms-v1" and card["order"] == "azimuth-v1"
    assert card["config"]["width"] == 16 and card["parameters"] == sum(p.numel() for p in model.parameters())
    if card["contract"] == CONTRACT:
        assert card["config"]["padding"] == "circular" and card["config"]["lights"] == "pixel"
    else:
        assert card["contract"] == CONTRACT_V1 and card["config"]["padding"] == "zeros"


def test_old_checkpoint_loads_and_exports_as_v1(tmp_path):
    # A checkpoint from before contract v2: its config has no padding or lights entry.
    torch.manual_seed(3)
    old = MTPSCNN(Config.v1(width=8)).eval()
    cfg = {k: v for k, v in vars(old.config).items() if k not in ("padding", "lights")}
    torch.save({"model": old.state_dict(), "config": cfg, "profile": "cpu"}, tmp_path / "old.pt")
    model, _ = load_checkpoint(tmp_path / "old.pt")
    assert model.config.contract == CONTRACT_V1 and model.config.padding == "zeros"
    x = model_inputs(model, 1, 6, 7, 7)
    assert x[1].shape == (1, 6, 3)
    path = export_onnx(model, tmp_path / "old.onnx")
    assert make_card(model, path, "cpu")["contract"] == CONTRACT_V1
    got = ort.InferenceSession(str(path)).run(None, dict(zip(INPUTS, (t.numpy() for t in x))))[0]
    with torch.no_grad():
        np.testing.assert_allclose(got, old(*x).numpy(), atol=1e-5)


def test_shipped_weights_match_their_card():
    onnx_path = Path(__file__).resolve().parents[1] / "weights" / "mtpscnn.onnx"
    card = json.loads(onnx_path.with_suffix(".json").read_text())
    assert card["onnx_sha256"] == sha256(onnx_path)
    assert (card["contract"], card["preprocess"], card["order"]) == ("mtpscnn-onnx/2", "rms-v1", "azimuth-v1")
    assert card["training"]["images"] == "16-16"  # the daemon's default subset
    cfg = Config.from_card(card["config"])
    assert cfg.contract == card["contract"] and cfg.card()["padding"] == "circular"
    assert card["receptive_radius"] == cfg.receptive_radius
    g = onnx.load(str(onnx_path))
    assert [i.name for i in g.graph.input] == list(INPUTS) and [o.name for o in g.graph.output] == list(OUTPUTS)
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    x = [t.numpy() for t in model_inputs(MTPSCNN(cfg), 1, 16, 12, 10)]
    out = sess.run(None, dict(zip(INPUTS, x)))[0]
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
