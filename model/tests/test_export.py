import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from mtpscnn.export import INPUTS, OPSET, OUTPUTS, example_inputs, export_onnx, make_card, sha256
from mtpscnn.net import MTPSCNN, Config

ALLOWED_OPS = {"Conv", "LeakyRelu", "ReduceMax", "Mul", "Add", "Div", "Concat", "Transpose",
               "Unsqueeze", "Pad", "ReduceL2", "Constant"}


@pytest.fixture(scope="module", params=[True, False], ids=["mask", "nomask"])
def exported(request, tmp_path_factory):
    torch.manual_seed(0)
    model = MTPSCNN(Config(width=16, mask=request.param)).eval()
    path = export_onnx(model, tmp_path_factory.mktemp("onnx") / "m.onnx")
    return model, path


def test_graph_follows_the_contract(exported):
    _, path = exported
    g = onnx.load(str(path))
    onnx.checker.check_model(g)
    assert [o.version for o in g.opset_import if o.domain in ("", "ai.onnx")] == [OPSET]
    assert [i.name for i in g.graph.input] == list(INPUTS)
    assert [o.name for o in g.graph.output] == list(OUTPUTS)
    dims = {i.name: [d.dim_param or d.dim_value for d in i.type.tensor_type.shape.dim]
            for i in list(g.graph.input) + list(g.graph.output)}
    assert dims == {"images": ["B", "Q", 3, "H", "W"], "lights": ["B", "Q", 3],
                    "mask": ["B", 1, "H", "W"], "normals": ["B", 3, "H", "W"]}
    assert {n.op_type for n in g.graph.node} <= ALLOWED_OPS


@pytest.mark.parametrize("b,q,h,w", [(1, 8, 16, 16), (1, 1, 5, 9), (2, 3, 31, 7), (1, 32, 20, 24), (1, 96, 8, 8)])
def test_onnxruntime_agrees_with_pytorch(exported, b, q, h, w):
    model, path = exported
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    x = example_inputs(b, q, h, w, seed=q * 100 + h)
    with torch.no_grad():
        want = model(*x).numpy()
    got = sess.run(None, dict(zip(INPUTS, (t.numpy() for t in x))))[0]
    assert got.shape == (b, 3, h, w)
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_card_carries_hash_and_receptive_radius(exported):
    model, path = exported
    card = make_card(model, path, "untrained")
    assert card["onnx_sha256"] == sha256(path) and len(card["onnx_sha256"]) == 64
    assert card["receptive_radius"] == 3
    assert card["contract"] == "mtpscnn-onnx/1" and card["preprocess"] == "rms-v1" and card["order"] == "azimuth-v1"
    assert card["config"]["width"] == 16 and card["parameters"] == sum(p.numel() for p in model.parameters())


def test_shipped_weights_match_their_card():
    import json
    from pathlib import Path

    onnx_path = Path(__file__).resolve().parents[1] / "weights" / "mtpscnn.onnx"
    card = json.loads(onnx_path.with_suffix(".json").read_text())
    assert card["onnx_sha256"] == sha256(onnx_path)
    assert (card["contract"], card["preprocess"], card["order"]) == ("mtpscnn-onnx/1", "rms-v1", "azimuth-v1")
    cfg = Config.from_card(card["config"])
    assert card["receptive_radius"] == cfg.receptive_radius
    g = onnx.load(str(onnx_path))
    assert [i.name for i in g.graph.input] == list(INPUTS) and [o.name for o in g.graph.output] == list(OUTPUTS)
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    x = [t.numpy() for t in example_inputs(1, 16, 12, 10)]
    out = sess.run(None, dict(zip(INPUTS, x)))[0]
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
