"""A small object in a large frame, as a DiLiGenT folder: the memory case of issue 12.

    python3 bench/big_frame.py OUT [--size 2048] [--radius 96] [--images 96]

A Lambertian sphere of `radius` pixels in the middle of a `size` x `size` frame, `images`
distant lights spread over the upper hemisphere (a golden-angle spiral), 16-bit RGB frames,
`Normal_gt.npy`. Needs numpy only (the PNGs are written with zlib).
"""

import argparse
import pathlib
import struct
import zlib

import numpy as np


def write_png(path, pixels, bit_depth, colour_type):
    """Writes rows of pixels (H x row-bytes, big-endian samples) as one-IDAT PNG."""
    h = pixels.shape[0]
    w = pixels.shape[1] // (3 if colour_type == 2 else 1)
    raw = b"".join(b"\0" + pixels[y].tobytes() for y in range(h))

    def chunk(kind, data):
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ihdr = struct.pack(">IIBBBBB", w, h, bit_depth, colour_type, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw, 1))
        + chunk(b"IEND", b"")
    )


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=pathlib.Path)
    p.add_argument("--size", type=int, default=2048)
    p.add_argument("--radius", type=int, default=96)
    p.add_argument("--images", type=int, default=96)
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)

    # Lights: a golden-angle spiral over elevations 20-80 degrees.
    k = np.arange(a.images)
    elevation = np.radians(20 + 60 * (k + 0.5) / a.images)
    azimuth = k * np.pi * (3 - np.sqrt(5))
    lights = np.stack(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)],
        axis=1,
    )

    # The sphere, in the workspace frame (x right, y up, z toward the camera).
    c = a.size / 2
    y, x = np.mgrid[0 : a.size, 0 : a.size].astype(np.float32)
    nx, ny = (x + 0.5 - c) / a.radius, -(y + 0.5 - c) / a.radius
    r2 = nx * nx + ny * ny
    mask = r2 < 1
    nz = np.sqrt(np.clip(1 - r2, 0, 1))
    normals = np.stack([nx, ny, nz], axis=-1) * mask[..., None]
    np.save(a.out / "Normal_gt.npy", normals.astype(np.float32))
    write_png(a.out / "mask.png", (mask * 255).astype(np.uint8), 8, 0)

    names = []
    for j, l in enumerate(lights):
        shade = np.clip(normals @ l.astype(np.float32), 0, None) * 0.8
        frame = (np.repeat(shade[..., None], 3, axis=-1) * 65535).round().astype(np.uint16)
        name = f"{j + 1:03}.png"
        write_png(a.out / name, frame.astype(">u2").reshape(a.size, a.size * 3), 16, 2)
        names.append(name)
    (a.out / "filenames.txt").write_text("\n".join(names) + "\n")
    (a.out / "light_directions.txt").write_text(
        "\n".join(" ".join(f"{v:.6f}" for v in l) for l in lights) + "\n"
    )
    (a.out / "light_intensities.txt").write_text("1 1 1\n" * a.images)


if __name__ == "__main__":
    main()
