"""MT-PS-CNN (the paper's network) in PyTorch.

Input layout follows the ONNX contract (CONTRACT.md): ``images [B, Q, 3, H, W]``,
``lights [B, Q, 3, H, W]`` (contract ``mtpscnn-onnx/2``: a unit light direction per pixel) or
``[B, Q, 3]`` (``mtpscnn-onnx/1``: one direction per image), ``mask [B, 1, H, W]``; output
``normals [B, 3, H, W]``. In PyTorch either lights layout is accepted by either version (a
``[B, Q, 3]`` tensor is the constant map); the ONNX export has the version's layout.

Inside, features are ``[B, C, Q, H, W]`` so that ``Conv3d`` sees the image axis as depth:

- initial: a 1x1x1 convolution over the 6 stacked channels (RGB + masked lighting map) of
  each image, equivalent to the paper's 6x1x1 stride-6 convolution on the ``6Q x H x W``
  stack, and with the same parameters;
- IRFE (inter-frame): ``(M, 1, 1)`` convolutions across neighbouring images, padded by
  ``M // 2`` images so that any ``Q >= 1`` works: circularly in ``mtpscnn-onnx/2`` (the
  azimuth-ordered frames are a circle; wrapping as often as needed when ``Q < M // 2``), with
  zeros in ``mtpscnn-onnx/1``;
- IAFE (intra-frame): ``(1, N, N)`` spatial convolutions inside each image;
- max over images, three 1x1 convolutions, L2 normalisation.

LeakyReLU(0.1) follows every convolution but the last; dropout follows the initial
convolution and each IRFE block (training only).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import torch
import torch.nn.functional as F
from torch import nn

STAGE_ORDERS = ("T-IRFE-IAFE", "T-IAFE-IRFE", "M-IRFE-IAFE")
#: The two ONNX contracts and what they fix: (frame padding, lights layout).
CONTRACTS = {"mtpscnn-onnx/1": ("zeros", "frame"), "mtpscnn-onnx/2": ("circular", "pixel")}
#: Variants: the paper's network, and one that refines a least-squares normal map.
VARIANTS = ("mtpscnn", "mtpscnn-prior")
#: The contract of the `mtpscnn-prior` variant: v2's inputs plus ``prior [B, 3, H, W]``
#: (not yet one the daemon runs).
PRIOR_CONTRACT = "mtpscnn-prior-onnx/1"


@dataclass(frozen=True)
class Config:
    """Network hyper-parameters; the defaults are the paper's configuration."""

    width: int = 128
    m: int = 5
    n: int = 3
    k: int = 3
    l: int = 3  # noqa: E741 (the paper's name)
    mask: bool = True
    stage_order: str = "T-IRFE-IAFE"
    dropout: float = 0.2
    #: Padding of the inter-frame convolutions along the frame axis: "circular" (v2), "zeros" (v1).
    padding: str = "circular"
    #: Lights input of the ONNX graph: "pixel" ``[B, Q, 3, H, W]`` (v2) or "frame" ``[B, Q, 3]`` (v1).
    lights: str = "pixel"
    #: "mtpscnn-prior": a least-squares normal map ``prior [B, 3, H, W]`` as an extra input
    #: (to every image's first convolution and to the head), and a residual head:
    #: normals = normalize(prior + correction), the correction starting at zero.
    variant: str = "mtpscnn"

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, not {self.variant!r}")
        if self.variant == "mtpscnn-prior" and self.padding != "circular":
            raise ValueError("the mtpscnn-prior variant builds on contract v2")
        if (self.padding, self.lights) not in CONTRACTS.values():
            raise ValueError(f"padding {self.padding!r} with lights {self.lights!r} is no contract; "
                             f"known: {CONTRACTS}")
        if self.stage_order not in STAGE_ORDERS:
            raise ValueError(f"stage_order must be one of {STAGE_ORDERS}, not {self.stage_order!r}")
        if self.m < 1 or self.m % 2 == 0 or self.n < 1 or self.n % 2 == 0:
            raise ValueError(f"M and N must be odd and positive (got M={self.m}, N={self.n})")
        if self.width < 1 or self.k < 0 or self.l < 0:
            raise ValueError("width must be positive, K and L non-negative")

    @property
    def contract(self) -> str:
        """The ONNX contract this configuration exports to."""
        if self.variant == "mtpscnn-prior":
            return PRIOR_CONTRACT
        return next(k for k, v in CONTRACTS.items() if v == (self.padding, self.lights))

    @property
    def prior(self) -> bool:
        return self.variant == "mtpscnn-prior"

    @classmethod
    def v1(cls, **kw) -> "Config":
        """A `mtpscnn-onnx/1` configuration (zero padding, one light direction per image)."""
        return cls(padding="zeros", lights="frame", **kw)

    @property
    def receptive_radius(self) -> int:
        """Spatial receptive radius in pixels: tiles need at least this much halo."""
        return self.l * (self.n // 2)

    def card(self) -> dict:
        """The ``config`` object of the model card (dropout is a training detail)."""
        d = asdict(self)
        d.pop("dropout")
        if d["variant"] == "mtpscnn":  # the plain network's card reads as before
            d.pop("variant")
        return d

    @classmethod
    def from_card(cls, d: dict) -> "Config":
        """From a card's or checkpoint's ``config``. Those written before contract v2 have no
        ``padding`` and ``lights``: they are v1 (zero padding, ``[B, Q, 3]`` lights)."""
        names = {f.name for f in fields(cls)}
        d = {"padding": "zeros", "lights": "frame", "variant": "mtpscnn", **d}
        return cls(**{k: v for k, v in d.items() if k in names})


def _act() -> nn.Module:
    return nn.LeakyReLU(0.1)


def circular_pad(x: torch.Tensor, p: int, dim: int, export: bool = False) -> torch.Tensor:
    """Pad `x` by `p` on both sides of axis `dim`, wrapping around: entry ``i`` of the result
    is ``x[(i - p) mod Q]``, for any ``Q >= 1`` (with ``Q < p`` it wraps more than once).

    The pads are the last and the first `p` entries of `p` copies of `x` concatenated, which
    is right for every Q without a branch on Q: the ONNX graph (Concat and Slice only) is one
    graph for all Q. Without `export` and with ``Q >= p`` the copies are skipped (same numbers).
    """
    if p == 0:
        return x
    src = x if p == 1 or (not export and x.shape[dim] >= p) else torch.cat([x] * p, dim=dim)
    return torch.cat([_slice(src, dim, -p, None), x, _slice(src, dim, 0, p)], dim=dim)


def _slice(x: torch.Tensor, dim: int, start: int, stop: int | None) -> torch.Tensor:
    idx = [slice(None)] * x.dim()
    idx[dim] = slice(start, stop)
    return x[tuple(idx)]


class FrameConv3d(nn.Conv3d):
    """A ``(M, 1, 1)`` inter-frame convolution whose frame axis is padded circularly by M // 2
    (its spatial padding stays the usual zeros). The parameters are a plain `nn.Conv3d`'s,
    so state dicts of either padding load into either."""

    def __init__(self, cin: int, cout: int, kernel_size, padding) -> None:
        super().__init__(cin, cout, kernel_size, padding=(0, *padding[1:]))
        self.frame_pad = padding[0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = circular_pad(x, self.frame_pad, 2, export=torch.onnx.is_in_onnx_export())
        return super().forward(x)


class MTPSCNN(nn.Module):
    """MT-PS-CNN; see the module documentation."""

    def __init__(self, config: Config = Config()) -> None:
        super().__init__()
        self.config = config
        w, m, n, p = config.width, config.m, config.n, config.dropout
        extra = 3 if config.prior else 0  # the prior normal beside each image, and into the head
        self.initial = nn.Sequential(nn.Conv3d(6 + extra, w, 1), _act(), nn.Dropout(p))

        def irfe() -> nn.Module:
            if config.padding == "circular":
                conv = FrameConv3d(w, w, (m, 1, 1), padding=(m // 2, 0, 0))
            else:
                conv = nn.Conv3d(w, w, (m, 1, 1), padding=(m // 2, 0, 0))
            return nn.Sequential(conv, _act(), nn.Dropout(p))

        def iafe() -> nn.Module:
            return nn.Sequential(nn.Conv3d(w, w, (1, n, n), padding=(0, n // 2, n // 2)), _act())

        irfes = [irfe() for _ in range(config.k)]
        iafes = [iafe() for _ in range(config.l)]
        if config.stage_order == "T-IRFE-IAFE":
            blocks = irfes + iafes
        elif config.stage_order == "T-IAFE-IRFE":
            blocks = iafes + irfes
        else:  # mixed: [IRFE1, IAFE1], [IRFE2, IAFE2], ..., then any left over
            blocks = []
            for i in range(max(config.k, config.l)):
                blocks += irfes[i : i + 1] + iafes[i : i + 1]
        self.blocks = nn.Sequential(*blocks)
        self.head = nn.Sequential(
            nn.Conv2d(w + extra, w, 1), _act(), nn.Conv2d(w, w, 1), _act(), nn.Conv2d(w, 3, 1)
        )
        if config.prior:  # the correction starts at zero: an untrained model returns the prior
            nn.init.zeros_(self.head[-1].weight)
            nn.init.zeros_(self.head[-1].bias)

    #: Run the 3-D convolutions as the equal 2-D ones in PyTorch (about 1.4x faster on CPUs);
    #: ONNX export always writes the 3-D graph of the contract.
    fast_2d: bool = True

    #: In the 2-D path keep features channels-last (NHWC): about 25 % faster convolutions on
    #: CPUs, and the inter-frame view is then a plain reinterpretation (no copies).
    channels_last: bool = True

    def _features_2d(self, x: torch.Tensor) -> torch.Tensor:
        """Stages up to the max over images, with 2-D convolutions and the same parameters.

        ``x [B, Q, 6, H, W]`` -> ``[B, C, H, W]``. Features stay ``[B*Q, C, H, W]``; an IRFE
        block sees them as ``[B, C, Q, H*W]`` with an ``(M, 1)`` kernel, an IAFE block as
        ``[B*Q, C, H, W]`` with an ``N x N`` kernel, which is what the (M,1,1) and (1,N,N)
        3-D convolutions compute. Channels-last, ``[B*Q, C, H, W]`` is stored as
        ``[B, Q, H*W, C]``, which is ``[B, C, Q, H*W]`` channels-last: the IRFE view is free.
        """
        b, q, c6, h, w = x.shape
        cl = self.channels_last
        y = x.reshape(b * q, c6, h, w)
        if cl:
            y = y.contiguous(memory_format=torch.channels_last)

        def conv(mod: nn.Conv3d, y: torch.Tensor, **kw) -> torch.Tensor:
            wt = mod.weight
            return F.conv2d(y, wt.reshape(wt.shape[0], wt.shape[1], -1, wt.shape[-1]) if wt.shape[2] > 1
                            else wt[:, :, 0], mod.bias, **kw)

        def to_frames(y: torch.Tensor) -> torch.Tensor:  # [B*Q, C, H, W] -> [B, C, Q, H*W]
            c = y.shape[1]
            if cl:
                return y.permute(0, 2, 3, 1).reshape(b, q, h * w, c).permute(0, 3, 1, 2)
            return y.reshape(b, q, c, h * w).transpose(1, 2)

        def from_frames(z: torch.Tensor) -> torch.Tensor:  # [B, C, Q, H*W] -> [B*Q, C, H, W]
            c = z.shape[1]
            if cl:
                return z.permute(0, 2, 3, 1).reshape(b * q, h, w, c).permute(0, 3, 1, 2)
            return z.transpose(1, 2).reshape(b * q, c, h, w)

        def run(seq: nn.Sequential, y: torch.Tensor) -> torch.Tensor:
            mod = seq[0]
            kq, kh, _ = mod.kernel_size
            if kq > 1:  # inter-frame: along the image axis
                z = to_frames(y)
                if isinstance(mod, FrameConv3d):
                    z = conv(mod, circular_pad(z, mod.frame_pad, 2), padding=(0, 0))
                else:
                    z = conv(mod, z, padding=(kq // 2, 0))
                y = from_frames(z)
            else:
                y = conv(mod, y, padding=kh // 2)
            for m in seq[1:]:
                y = m(y)
            return y

        y = run(self.initial, y)
        for blk in self.blocks:
            y = run(blk, y)
        return torch.amax(y.reshape(b, q, -1, h, w), dim=1)

    def forward(self, images: torch.Tensor, lights: torch.Tensor, mask: torch.Tensor,
                prior: torch.Tensor | None = None) -> torch.Tensor:
        # Lighting map: the light direction in every pixel, zeroed on the background if masked.
        # v2 gives it per pixel [B, Q, 3, H, W]; v1 (and PyTorch callers) one per image [B, Q, 3].
        lmap = lights if lights.dim() == 5 else lights.unsqueeze(-1).unsqueeze(-1)
        if self.config.mask:
            lmap = lmap * mask.unsqueeze(1)  # [B, Q, 3, H, W]
        else:
            # Same broadcast with a mask of ones; keeps `mask` an input with plain Mul/Add.
            lmap = lmap * (mask * 0.0 + 1.0).unsqueeze(1)
        parts = [images, lmap]
        if self.config.prior:
            if prior is None:
                raise ValueError("the mtpscnn-prior variant needs the least-squares normal map `prior`")
            prior = prior * mask  # [B, 3, H, W]
            parts.append(prior.unsqueeze(1) * (images[:, :, :1] * 0.0 + 1.0))  # broadcast over Q
        x = torch.cat(parts, dim=2)  # [B, Q, 6 (+3), H, W]
        if torch.onnx.is_in_onnx_export() or not self.fast_2d:
            x = x.transpose(1, 2)  # [B, 6, Q, H, W]
            x = self.initial(x)
            x = self.blocks(x)
            x = torch.amax(x, dim=2)  # [B, C, H, W]
        else:
            x = self._features_2d(x)
        if self.config.prior:
            x = prior + self.head(torch.cat([x, prior], dim=1))
        else:
            x = self.head(x)
        # L2 normalisation as ReduceL2 + Add + Div (all within tract-onnx's operators).
        return x / (torch.linalg.vector_norm(x, dim=1, keepdim=True) + 1e-12)


def count_parameters(model: nn.Module) -> int:
    """Number of learnable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
