import math

import numpy as np
import pytest
import torch

from mtpscnn.data import (Batcher, Dataset, DatasetError, dihedral, finish, lambertian_samples, order_torch,
                          rescale, write_dataset)
from mtpscnn.preprocess import preprocess


def normals_of(h):
    gy, gx = np.gradient(h)
    n = np.stack([-gx, gy, np.ones_like(h)])
    return n / np.linalg.norm(n, axis=0, keepdims=True)


@pytest.mark.parametrize("code", range(8))
def test_dihedral_moves_normals_and_lights_with_the_geometry(code):
    rng = np.random.default_rng(code)
    s = 12
    yy, xx = np.mgrid[0:s, 0:s]
    h = 3 * np.exp(-((xx - 4.0) ** 2 + (yy - 7.5) ** 2) / 10) + 0.3 * xx - 0.1 * yy * xx / s
    n = torch.tensor(normals_of(h), dtype=torch.float32)
    lights = torch.nn.functional.normalize(torch.tensor(rng.normal(size=(5, 3)) + [0, 0, 2], dtype=torch.float32), dim=1)
    images = torch.einsum("qc,chw->qhw", lights, n).clamp_min(0)[:, None].expand(5, 3, s, s).contiguous()
    mask = torch.ones(s, s)
    img2, n2, _, l2 = dihedral(images, n, mask, lights, code)
    # Geometry: the same flip applied to the height field gives the transformed normals.
    ht = torch.tensor(h)
    if code & 1:
        ht = ht.flip(-1)
    if code & 2:
        ht = ht.flip(-2)
    if code & 4:
        ht = ht.T
    torch.testing.assert_close(n2, torch.tensor(normals_of(ht.numpy()), dtype=torch.float32), atol=1e-6, rtol=0)
    # Lights: shading the transformed surface under the transformed lights gives the moved images.
    torch.testing.assert_close(img2[:, 0], torch.einsum("qc,chw->qhw", l2, n2).clamp_min(0), atol=1e-6, rtol=0)


def test_rescale_keeps_unit_normals_and_a_binary_mask():
    d = lambertian_samples(1, 4, 24, seed=3)
    img, n, m = rescale(torch.tensor(d["images"][0]), torch.tensor(d["normals"][0]), torch.tensor(d["mask"][0]).float(), 17)
    assert img.shape == (4, 3, 17, 17) and n.shape == (3, 17, 17)
    assert set(m.unique().tolist()) <= {0.0, 1.0}
    norms = n.norm(dim=0)
    torch.testing.assert_close(norms[m > 0], torch.ones(int(m.sum())), atol=1e-5, rtol=0)
    assert torch.all(norms[m == 0] == 0)


def test_torch_preprocessing_equals_the_reference():
    d = lambertian_samples(3, 9, 10, seed=5)
    d["lights"][1, 4] = d["lights"][1, 2]  # an exact azimuth tie takes the reference's path
    t = {k: torch.tensor(v).float() for k, v in d.items()}
    out = finish(t["images"], t["intensities"], t["lights"], t["mask"], t["normals"])
    for b in range(3):
        frames = np.transpose(d["images"][b], (0, 2, 3, 1))
        images, lights, order = preprocess(frames, d["lights"][b], d["intensities"][b], d["mask"][b])
        np.testing.assert_allclose(out["images"][b].numpy(), images, rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(out["lights"][b].numpy(), lights)
        np.testing.assert_array_equal(order_torch(t["lights"][b:b + 1])[0].numpy(), order)


def test_batches_have_the_contract_shapes_and_unit_rms(tmp_path):
    root = write_dataset(tmp_path / "d", lambertian_samples(10, 12, 24, seed=1), shard_size=4)
    ds = Dataset(root)
    assert (len(ds), ds.q, ds.s, ds.shard_sizes) == (10, 12, 24, [4, 4, 2])
    bt = Batcher(ds, batch=3, images_min=5, images_max=40, crop=16, seed=0)
    assert bt.image_counts() == (5, 12)
    seen = set()
    for _ in range(6):
        b = bt.train_batch()
        q = b["images"].shape[1]
        seen.add(q)
        assert b["images"].shape == (3, q, 3, 16, 16) and b["lights"].shape == (3, q, 3)
        assert b["mask"].shape == (3, 1, 16, 16) and b["normals"].shape == (3, 3, 16, 16)
        m = b["mask"][:, 0] > 0
        rms = b["images"].square().mean(dim=(1, 2)).sqrt()
        lit = rms > 0
        torch.testing.assert_close(rms[lit], torch.ones(int(lit.sum())), atol=1e-4, rtol=0)
        assert not torch.any(lit & ~m)
        phi = torch.atan2(b["lights"][..., 1], b["lights"][..., 0])
        assert torch.all(phi[:, 1:] >= phi[:, :-1])
    assert len(seen) > 1  # a random number of images per batch
    vb = list(Batcher(ds, crop=16).val_batches(images=8, batch=4))
    assert [v["images"].shape[0] for v in vb] == [4, 4, 2] and vb[0]["images"].shape[1:] == (8, 3, 24, 24)


def test_bad_dataset_folders_are_refused(tmp_path):
    with pytest.raises(DatasetError, match="dataset.json"):
        Dataset(tmp_path)
    root = write_dataset(tmp_path / "d", lambertian_samples(2, 4, 8))
    (root / "shard-00000" / "mask.npy").unlink()
    with pytest.raises(DatasetError, match="mask.npy"):
        Dataset(root)
    root = write_dataset(tmp_path / "e", lambertian_samples(2, 4, 8), meta={"format": "something-else"})
    with pytest.raises(DatasetError, match="format"):
        Dataset(root)


def test_log_distribution_of_image_counts_covers_each_octave(tmp_path):
    ds = Dataset(write_dataset(tmp_path / "d", lambertian_samples(4, 64, 8, seed=1)))
    bt = Batcher(ds, batch=1, images_min=8, images_max=64, crop=8, rescale=False, flips=False, images_dist="log")
    qs = np.array([bt.train_batch()["images"].shape[1] for _ in range(300)])
    assert qs.min() >= 8 and qs.max() <= 64
    octaves = [((qs >= a) & (qs < 2 * a)).mean() for a in (8, 16, 32)]
    assert all(0.2 < f < 0.47 for f in octaves), octaves
