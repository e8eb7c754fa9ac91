"""A small PNG reader (numpy and zlib only) for DiLiGenT's 16-bit RGB frames and masks.

Pillow reads 16-bit RGB PNGs as 8-bit, and a larger image library is not otherwise needed.
Supports bit depths 8 and 16, grey, grey+alpha, RGB and RGBA, non-interlaced.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}


class PngError(ValueError):
    """A PNG this reader cannot decode."""


def _unfilter(raw: bytes, h: int, stride: int, bpp: int) -> np.ndarray:
    rows = np.frombuffer(raw, dtype=np.uint8)
    if rows.size != h * (stride + 1):
        raise PngError(f"image data has {rows.size} bytes, expected {h * (stride + 1)}")
    rows = rows.reshape(h, stride + 1)
    out = np.zeros((h, stride), dtype=np.uint8)
    prev = np.zeros(stride, dtype=np.uint8)
    for y in range(h):
        f, r = rows[y, 0], rows[y, 1:]
        if f == 0:
            cur = r.copy()
        elif f == 1:  # Sub: a running sum per byte lane, mod 256
            cur = (np.cumsum(r.reshape(-1, bpp).astype(np.uint32), axis=0) % 256).astype(np.uint8).reshape(-1)
        elif f == 2:  # Up
            cur = r + prev
        elif f in (3, 4):  # Average, Paeth: sequential along the row
            cur = bytearray(r.tobytes())
            up = prev.tobytes()
            if f == 3:
                for i in range(stride):
                    left = cur[i - bpp] if i >= bpp else 0
                    cur[i] = (cur[i] + ((left + up[i]) >> 1)) & 0xFF
            else:
                for i in range(stride):
                    a = cur[i - bpp] if i >= bpp else 0
                    b = up[i]
                    c = up[i - bpp] if i >= bpp else 0
                    p = a + b - c
                    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                    pred = a if (pa <= pb and pa <= pc) else (b if pb <= pc else c)
                    cur[i] = (cur[i] + pred) & 0xFF
            cur = np.frombuffer(bytes(cur), dtype=np.uint8)
        else:
            raise PngError(f"unknown filter type {f} in row {y}")
        out[y] = cur
        prev = out[y]
    return out


def read_png(path: str | Path) -> np.ndarray:
    """Pixels as ``[H, W, C]`` uint8 or uint16 (C = 1, 2, 3 or 4)."""
    data = Path(path).read_bytes()
    if not data.startswith(_SIGNATURE):
        raise PngError(f"{path}: not a PNG file")
    i, ihdr, idat = 8, None, []
    while i + 8 <= len(data):
        (n,) = struct.unpack(">I", data[i : i + 4])
        kind, body = data[i + 4 : i + 8], data[i + 8 : i + 8 + n]
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
        i += 12 + n
    if ihdr is None:
        raise PngError(f"{path}: no IHDR chunk")
    w, h, depth, colour, _, _, interlace = ihdr
    if depth not in (8, 16) or colour not in _CHANNELS or interlace:
        raise PngError(f"{path}: unsupported PNG (bit depth {depth}, colour type {colour}, interlace {interlace})")
    c = _CHANNELS[colour]
    bpp = c * depth // 8
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error as e:
        raise PngError(f"{path}: {e}") from e
    px = _unfilter(raw, h, w * bpp, bpp)
    if depth == 16:
        return px.view(">u2").astype(np.uint16).reshape(h, w, c)
    return px.reshape(h, w, c)
