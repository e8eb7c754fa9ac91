import math

import numpy as np

from mtpscnn import fixtures
from mtpscnn.preprocess import azimuth, azimuth_order, preprocess, rms_v1


def test_fixture_on_disk_is_what_the_implementation_writes():
    made = fixtures.make()
    for name, want in made.items():
        got = np.load(fixtures.DIR / f"{name}.npy")
        assert got.dtype == want.dtype and got.shape == want.shape, name
        np.testing.assert_array_equal(got, want, err_msg=name)


def test_fixture_order_by_hand():
    # azimuths: f3 -0.93, f6 -0.14, f2 0, f4 = f0 = pi/4 (f4 has the larger l_z), f5 2.27, f1 -pi -> +pi
    assert fixtures.make()["order"].tolist() == [3, 6, 2, 4, 0, 5, 1]


def test_azimuth_range_is_half_open_at_minus_pi():
    phi = azimuth(np.array([[-1.0, -0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(phi, [math.pi, math.pi, -math.pi / 2, 0.0])


def test_ties_within_1e6_go_by_larger_lz_then_index():
    a = [math.cos(0.5), math.sin(0.5), 0.3]
    b = [math.cos(0.5 + 5e-7), math.sin(0.5 + 5e-7), 0.9]  # within 1e-6 of a: tie, larger z first
    c = [math.cos(0.5 - 5e-7), math.sin(0.5 - 5e-7), 0.3]  # ties with a on z too: by index
    d = [math.cos(0.6), math.sin(0.6), 0.99]  # not a tie
    e = [math.cos(-1.0), math.sin(-1.0), 0.1]
    assert azimuth_order(np.array([a, b, c, d, e])).tolist() == [4, 1, 0, 2, 3]


def test_rms_v1_steps():
    rng = np.random.default_rng(0)
    q, h, w = 5, 4, 3
    frames = rng.uniform(0, 1, (q, h, w, 3)).astype(np.float32)
    dark = np.full((h, w, 3), 0.1, np.float32)
    e = rng.uniform(0.5, 2, (q, 3)).astype(np.float32)
    mask = np.ones((h, w), np.uint8)
    mask[0, 0] = 0
    frames[:, 1, 1] = 0.05  # below dark in every frame: stays zero
    x = rms_v1(frames, e, mask, dark)
    want = np.maximum(frames - dark, 0) / e[:, None, None, :]
    want[:, 0, 0] = 0
    s = np.sqrt((want**2).mean(axis=(0, 3)))
    ok = s > 1e-8
    want[:, ok] /= s[ok][None, :, None]
    np.testing.assert_allclose(x, want, rtol=1e-6, atol=1e-7)
    assert np.all(x[:, 0, 0] == 0) and np.all(x[:, 1, 1] == 0)
    rms = np.sqrt((x**2).mean(axis=(0, 3)))
    np.testing.assert_allclose(rms[ok], 1.0, rtol=1e-5)
    # without a dark frame nothing is subtracted, and global scale does not matter
    np.testing.assert_allclose(rms_v1(frames * 3.0, e, mask), rms_v1(frames, e, mask), rtol=1e-5)


def test_preprocess_is_per_pixel_so_crops_agree():
    f = fixtures.make()
    full, _, _ = preprocess(f["frames"], f["lights"], f["intensities"], f["mask"], f["dark"])
    crop, _, _ = preprocess(f["frames"][:, 1:4, 2:5], f["lights"], f["intensities"], f["mask"][1:4, 2:5],
                            f["dark"][1:4, 2:5])
    np.testing.assert_array_equal(crop, full[:, :, 1:4, 2:5])


def test_preprocess_layout_and_lights_follow_order():
    f = fixtures.make()
    images, lights, order = preprocess(f["frames"], f["lights"], f["intensities"], f["mask"], f["dark"])
    assert images.shape == (7, 3, 5, 6) and images.dtype == np.float32
    np.testing.assert_array_equal(lights, f["lights"][order])
    assert sorted(order.tolist()) == list(range(7))
