"""`mtpscnn.rotation`: circular padding leaves the validation error unchanged under a rotation
of the frame order; zero padding (contract v1) does not."""

import torch

from mtpscnn.data import Batcher, Dataset, lambertian_samples, write_dataset
from mtpscnn.net import MTPSCNN, Config
from mtpscnn.rotation import rotated_errors


def test_circular_padding_is_invariant_and_zero_padding_is_not(tmp_path):
    ds = Dataset(write_dataset(tmp_path / "d", lambertian_samples(4, 12, 16, seed=2)))
    batcher = Batcher(ds, batch=4, crop=ds.s)
    torch.manual_seed(0)
    v2 = MTPSCNN(Config(width=8)).eval()
    torch.manual_seed(0)
    v1 = MTPSCNN(Config.v1(width=8)).eval()
    e2 = rotated_errors(v2, batcher, 12, [0, 3, 6])
    e1 = rotated_errors(v1, batcher, 12, [0, 3, 6])
    # Untrained, the networks' outputs are mostly their biases: the v1 network's spread is
    # small (about 2e-4 degrees) but far above the v2 network's float error.
    assert max(e2.values()) - min(e2.values()) < 1e-5, e2
    assert max(e1.values()) - min(e1.values()) > 5e-5, e1
