import pytest
import torch

from mtpscnn.export import example_inputs
from mtpscnn.net import STAGE_ORDERS, MTPSCNN, Config, count_parameters


def test_paper_configuration_has_723k_parameters():
    n = count_parameters(MTPSCNN(Config(width=128, m=5, n=3, k=3, l=3)))
    print(f"paper configuration: {n:,} parameters")
    # 6*128+128 + 3*(128*128*5+128) + 3*(128*128*9+128) + 2*(128*128+128) + 128*3+3
    assert n == 723_203


@pytest.mark.parametrize("order", STAGE_ORDERS)
@pytest.mark.parametrize("mask", [True, False])
def test_output_shape_and_unit_norm_for_every_switch(order, mask):
    model = MTPSCNN(Config(width=8, m=3, n=3, k=2, l=2, mask=mask, stage_order=order)).eval()
    for q, h, w in [(1, 5, 7), (4, 9, 6), (13, 8, 8)]:
        out = model(*example_inputs(2, q, h, w))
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


def test_images_are_seen_in_order():
    # The inter-frame convolutions make the output depend on the order of images.
    torch.manual_seed(2)
    model = MTPSCNN(Config(width=8)).eval()
    images, lights, mask = example_inputs(1, 8, 6, 6)
    perm = torch.tensor([3, 1, 7, 0, 5, 2, 6, 4])
    assert not torch.allclose(model(images, lights, mask), model(images[:, perm], lights[:, perm], mask))


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError):
        Config(stage_order="sideways")
    with pytest.raises(ValueError):
        Config(m=4)


@pytest.mark.parametrize("order", STAGE_ORDERS)
def test_fast_2d_training_path_equals_the_3d_graph(order):
    # Training runs the 3-D convolutions as 2-D ones; export writes the 3-D graph. Same numbers.
    torch.manual_seed(1)
    model = MTPSCNN(Config(width=8, m=5, n=3, k=2, l=2, stage_order=order)).eval()
    x = example_inputs(2, 7, 9, 11)
    model.fast_2d = True
    fast = model(*x)
    model.fast_2d = False
    slow = model(*x)
    assert torch.allclose(fast, slow, atol=1e-5)
