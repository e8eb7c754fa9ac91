"""The README's inspection picture: normals, albedo, mean curvature, defects and the part
relit at grazing light (albedo * max(n . l, 0), as GET /v1/captures/{id}/relight.png shades
it), side by side, from a `rigd reconstruct --inspect` output folder.

    python3 docs/inspection/make_panel.py /tmp/plate-ls docs/inspection/panel.png
"""
import sys

import numpy as np
from PIL import Image

folder, out = sys.argv[1], sys.argv[2]
views = [Image.open(f"{folder}/{n}").convert("RGB") for n in
         ("normal.png", "albedo.png", "curvature.png", "defects.png")]
n = np.load(f"{folder}/normal.npy")
a = np.load(f"{folder}/albedo.npy")
mask = np.abs(n).sum(axis=2) > 0
az, el = np.radians(0.0), np.radians(10.0)
light = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
lit = a * np.clip(n @ light, 0, None)[..., None]
white = np.percentile(a.max(axis=2)[mask], 99)
view = (np.clip(lit / white, 0, 1) ** (1 / 2.2) * 255).round().astype(np.uint8)
views.append(Image.fromarray(view))
size = 192
panel = Image.new("RGB", (size * len(views) + 4 * (len(views) - 1), size), "white")
for i, v in enumerate(views):
    panel.paste(v.resize((size, size), Image.NEAREST), (i * (size + 4), 0))
panel.save(out, optimize=True)
