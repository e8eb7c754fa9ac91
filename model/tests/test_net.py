import pytest
import torch

from mtpscnn.export import example_inputs, model_inputs
from mtpscnn.net import STAGE_ORDERS, MTPSCNN, Config, circular_pad, count_parameters


def test_paper_configuration_has_723k_parameters():
    for cfg in (Config(width=128, m=5, n=3, k=3, l=3), Config.v1(width=128)):
        n = count_parameters(MTPSCNN(cfg))
        print(f"paper configuration ({cfg.contract}): {n:,} parameters")
        # 6*128+128 + 3*(128*128*5+128) + 3*(128*128*9+128) + 2*(128*128+128) + 128*3+3
        assert n == 723_203
    assert count_parameters(MTPSCNN(Config(width=32))) == 45_635  # the cpu32 profile


def test_defaults_are_contract_v2_and_old_cards_read_as_v1():
    assert Config().contract == "mtpscnn-onnx/2" and Config().card()["padding"] == "circular"
    assert Config.v1().contract == "mtpscnn-onnx/1"
    old = {"width": 16, "m": 5, "n": 3, "k": 3, "l": 3, "mask": True, "stage_order": "T-IRFE-IAFE"}
    assert Config.from_card(old).contract == "mtpscnn-onnx/1"
    assert Config.from_card(Config(width=16).card()) == Config(width=16)
    with pytest.raises(ValueError):
        Config(padding="circular", lights="frame")  # no such contract


@pytest.mark.parametrize("q", range(1, 8))
@pytest.mark.parametrize("p", [0, 1, 2, 3])
def test_circular_pad_wraps_as_often_as_needed(q, p):
    x = torch.arange(q, dtype=torch.float32).view(1, 1, q, 1) + torch.zeros(2, 3, q, 4)
    want = torch.tensor([(i - p) % q for i in range(q + 2 * p)], dtype=torch.float32)
    for export in (False, True):
        got = circular_pad(x, p, 2, export=export)
        assert got.shape == (2, 3, q + 2 * p, 4)
        assert torch.equal(got[0, 0, :, 0], want)


@pytest.mark.parametrize("order", STAGE_ORDERS)
@pytest.mark.parametrize("q", [1, 2, 3, 4, 5, 9])
def test_v2_is_invariant_to_rotating_the_frame_circle_and_v1_is_not(order, q):
    # Circular padding makes every inter-frame layer equivariant to a cyclic shift of the
    # frames; the max over frames then makes the output invariant. Untrained weights.
    torch.manual_seed(q)
    v2 = MTPSCNN(Config(width=8, m=5, k=3, l=2, stage_order=order)).eval()
    v1 = MTPSCNN(Config.v1(width=8, m=5, k=3, l=2, stage_order=order)).eval()
    v1.load_state_dict(v2.state_dict())
    images, lights, mask = model_inputs(v2, 2, q, 7, 6, seed=q)
    with torch.no_grad():
        for fast in (True, False):
            v2.fast_2d = v1.fast_2d = fast
            base2 = v2(images, lights, mask)
            base1 = v1(images, lights[:, :, :, 3, 3], mask)
            moved1 = []
            for k in range(1, q):
                rolled = (images.roll(k, dims=1), lights.roll(k, dims=1))
                torch.testing.assert_close(v2(*rolled, mask), base2, atol=1e-6, rtol=0)
                moved1.append((v1(rolled[0], rolled[1][:, :, :, 3, 3], mask) - base1).abs().max().item())
            if q >= 3:  # with one or two frames every rotation is also a reflection or the identity
                assert max(moved1) > 1e-5, moved1  # float error is ~1e-7


def test_v2_takes_per_pixel_lights_and_a_constant_map_equals_one_direction():
    torch.manual_seed(4)
    model = MTPSCNN(Config(width=8)).eval()
    images, lights, mask = model_inputs(model, 1, 6, 9, 8)
    assert lights.shape == (1, 6, 3, 9, 8)
    const = lights[:, :, :, 4, 4]
    with torch.no_grad():
        a = model(images, const[..., None, None].expand_as(lights), mask)
        torch.testing.assert_close(a, model(images, const, mask))
        assert (model(images, lights, mask) - a).abs().max() > 1e-5  # the per-pixel map is used


@pytest.mark.parametrize("order", STAGE_ORDERS)
@pytest.mark.parametrize("mask", [True, False])
@pytest.mark.parametrize("version", [1, 2])
def test_output_shape_and_unit_norm_for_every_switch(order, mask, version):
    cfg = dict(width=8, m=3, n=3, k=2, l=2, mask=mask, stage_order=order)
    model = MTPSCNN(Config(**cfg) if version == 2 else Config.v1(**cfg)).eval()
    for q, h, w in [(1, 5, 7), (2, 4, 4), (4, 9, 6), (13, 8, 8)]:
        out = model(*model_inputs(model, 2, q, h, w))
        assert out.shape == (2, 3, h, w)
        assert torch.allclose(out.norm(dim=1), torch.ones(2, h, w), atol=1e-5)


def test_mask_switch_changes_what_the_network_sees():
    torch.manual_seed(0)
    a = MTPSCNN(Config(width=8, mask=True)).eval()
    b = MTPSCNN(Config(width=8, mask=False)).eval()
    b.load_state_dict(a.state_dict())
    x = example_inputs(1, 6, 10, 10)
    full = torch.ones_like(x[2])
    # With a full mask both agree; with a partial mask only the masked model changes.
    assert torch.allclose(a(x[0], x[1], full), b(x[0], x[1], full))
    assert not torch.allclose(a(*x), b(*x))
    assert torch.allclose(b(*x), b(x[0], x[1], full))


def test_receptive_radius_is_l_times_half_n():
    # Changing one input pixel changes outputs only within L * (N // 2) pixels.
    cfg = Config(width=8, n=3, l=3)
    torch.manual_seed(1)
    model = MTPSCNN(cfg).eval()
    images, lights, mask = example_inputs(1, 5, 15, 15)
    mask = torch.ones_like(mask)
    base = model(images, lights, mask)
    images2 = images.clone()
    images2[0, :, :, 7, 7] += 1.0
    diff = (model(images2, lights, mask) - base).abs().amax(dim=1)[0]
    changed = (diff > 0).nonzero()
    r = cfg.receptive_radius
    assert r == 3
    assert (changed - 7).abs().max() == r


@pytest.mark.parametrize("version", [1, 2])
def test_images_are_seen_in_order(version):
    # The inter-frame convolutions make the output depend on the order of images (up to
    # rotations of the circle, for v2).
    torch.manual_seed(2)
    model = MTPSCNN(Config(width=8) if version == 2 else Config.v1(width=8)).eval()
    images, lights, mask = model_inputs(model, 1, 8, 6, 6)
    perm = torch.tensor([3, 1, 7, 0, 5, 2, 6, 4])
    assert not torch.allclose(model(images, lights, mask), model(images[:, perm], lights[:, perm], mask))


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError):
        Config(stage_order="sideways")
    with pytest.raises(ValueError):
        Config(m=4)


@pytest.mark.parametrize("order", STAGE_ORDERS)
@pytest.mark.parametrize("version", [1, 2])
@pytest.mark.parametrize("q", [1, 2, 7])
def test_fast_2d_training_path_equals_the_3d_graph(order, version, q):
    # Training runs the 3-D convolutions as 2-D ones; export writes the 3-D graph. Same numbers.
    torch.manual_seed(1)
    cfg = dict(width=8, m=5, n=3, k=2, l=2, stage_order=order)
    model = MTPSCNN(Config(**cfg) if version == 2 else Config.v1(**cfg)).eval()
    x = model_inputs(model, 2, q, 9, 11)
    model.fast_2d = False
    slow = model(*x)
    model.fast_2d = True
    for cl in (True, False):  # channels-last (the default) and plain layouts
        model.channels_last = cl
        assert torch.allclose(model(*x), slow, atol=1e-5)
