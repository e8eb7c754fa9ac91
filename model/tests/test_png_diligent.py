import struct
import zlib

import numpy as np
import pytest

from mtpscnn.diligent import read_folder
from mtpscnn.evaluate import errors, least_squares, spread_lights
from mtpscnn.png import PngError, read_png

from conftest import require_data



def _paeth(a, b, c):
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    return a if pa <= pb and pa <= pc else (b if pb <= pc else c)


def encode(px: np.ndarray, colour: int) -> bytes:
    """A PNG with every row filtered by a different filter type (0-4 in turn)."""
    h, w, c = px.shape
    depth = 16 if px.dtype == np.uint16 else 8
    rows = px.astype(">u2" if depth == 16 else np.uint8).reshape(h, -1).view(np.uint8).reshape(h, -1)
    bpp = c * depth // 8
    out, prev = bytearray(), np.zeros(rows.shape[1], np.int64)
    for y in range(h):
        f, cur = y % 5, rows[y].astype(np.int64)
        left = np.concatenate([np.zeros(bpp, np.int64), cur[:-bpp]])
        upleft = np.concatenate([np.zeros(bpp, np.int64), prev[:-bpp]])
        pred = [np.zeros_like(cur), left, prev, (left + prev) // 2,
                np.array([_paeth(a, b, cc) for a, b, cc in zip(left, prev, upleft)])][f]
        out += bytes([f]) + bytes(((cur - pred) % 256).astype(np.uint8))
        prev = cur

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(bytes(out))) + chunk(b"IEND", b""))


@pytest.mark.parametrize("dtype,c,colour", [(np.uint16, 3, 2), (np.uint8, 3, 2), (np.uint8, 1, 0), (np.uint16, 4, 6)])
def test_png_reader_undoes_every_filter(tmp_path, dtype, c, colour):
    rng = np.random.default_rng(0)
    px = rng.integers(0, np.iinfo(dtype).max + 1, size=(11, 7, c), dtype=np.int64).astype(dtype)
    p = tmp_path / "x.png"
    p.write_bytes(encode(px, colour))
    got = read_png(p)
    assert got.dtype == dtype
    np.testing.assert_array_equal(got, px)


def test_png_reader_refuses_other_files(tmp_path):
    p = tmp_path / "x.png"
    p.write_bytes(b"GIF89a....")
    with pytest.raises(PngError, match="not a PNG"):
        read_png(p)


def test_least_squares_on_the_diligent_ball_16_lights():
    ball = require_data("diligent-ball")
    lights = np.loadtxt(ball / "light_directions.txt")
    idx = spread_lights(lights, 16)
    assert len(set(idx.tolist())) == 16
    f = read_folder(ball, only=idx)
    assert f.frames.shape == (16, 512, 612, 3) and f.mask.sum() > 10000
    assert 0.0 <= f.frames.min() and f.frames.max() <= 1.0
    e = errors(least_squares(f.frames, f.lights, f.intensities, f.mask), f.normals, f.mask)
    # Ours gives 4.32 deg with these 16 lights (4.29 with all 96; DiLiGenT publishes 4.10).
    assert 3.8 < e["mean_deg"] < 4.8, e


def test_spread_lights_covers_the_directions():
    rng = np.random.default_rng(1)
    l = rng.normal(size=(200, 3))
    l[:, 2] = np.abs(l[:, 2])
    l /= np.linalg.norm(l, axis=1, keepdims=True)
    idx = spread_lights(l, 16)
    # every light is near a chosen one; a random pick of 16 leaves bigger holes
    def hole(sel):
        return np.degrees(np.arccos(np.clip(l @ l[sel].T, -1, 1)).min(axis=1).max())
    assert hole(idx) < min(hole(rng.choice(200, 16, replace=False)) for _ in range(20))


def test_per_class_comparison_on_dataset_samples(tmp_path):
    import torch

    from mtpscnn.data import Dataset, lambertian_samples, write_dataset
    from mtpscnn.evaluate import Cnn
    from mtpscnn.evaluate_sim import evaluate_dataset
    from mtpscnn.export import export_onnx
    from mtpscnn.net import MTPSCNN, Config

    ds = Dataset(write_dataset(tmp_path / "d", lambertian_samples(3, 20, 16, seed=4)))
    torch.manual_seed(0)
    onnx_path = export_onnx(MTPSCNN(Config(width=8)), tmp_path / "m.onnx")
    res = evaluate_dataset({"cnn": Cnn(onnx_path, threads=1)}, ds, images=12)
    assert set(res) == {"matte", "all"}
    assert res["all"]["pixels"] == int(ds.mask.sum())
    # Lambertian blobs with attached shadows only: least squares is close, an untrained net is not.
    assert res["all"]["least_squares"] < 12 < res["all"]["cnn"]
