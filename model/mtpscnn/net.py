"""MT-PS-CNN (the paper's network) in PyTorch.

Input layout follows the ONNX contract (CONTRACT.md): ``images [B, Q, 3, H, W]``,
``lights [B, Q, 3]``, ``mask [B, 1, H, W]``; output ``normals [B, 3, H, W]``.

Inside, features are ``[B, C, Q, H, W]`` so that ``Conv3d`` sees the image axis as depth:

- initial: a 1x1x1 convolution over the 6 stacked channels (RGB + masked lighting map) of
  each image, equivalent to the paper's 6x1x1 stride-6 convolution on the ``6Q x H x W``
  stack, and with the same parameters;
- IRFE (inter-frame): ``(M, 1, 1)`` convolutions across neighbouring images, padded by
  ``M // 2`` images so that any ``Q >= 1`` works;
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

    def __post_init__(self) -> None:
        if self.stage_order not in STAGE_ORDERS:
            raise ValueError(f"stage_order must be one of {STAGE_ORDERS}, not {self.stage_order!r}")
        if self.m < 1 or self.m % 2 == 0 or self.n < 1 or self.n % 2 == 0:
            raise ValueError(f"M and N must be odd and positive (got M={self.m}, N={self.n})")
        if self.width < 1 or self.k < 0 or self.l < 0:
            raise ValueError("width must be positive, K and L non-negative")

    @property
    def receptive_radius(self) -> int:
        """Spatial receptive radius in pixels: tiles need at least this much halo."""
        return self.l * (self.n // 2)

    def card(self) -> dict:
        """The ``config`` object of the model card (dropout is a training detail)."""
        d = asdict(self)
        d.pop("dropout")
        return d

    @classmethod
    def from_card(cls, d: dict) -> "Config":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


def _act() -> nn.Module:
    return nn.LeakyReLU(0.1)


class MTPSCNN(nn.Module):
    """MT-PS-CNN; see the module documentation."""

    def __init__(self, config: Config = Config()) -> None:
        super().__init__()
        self.config = config
        w, m, n, p = config.width, config.m, config.n, config.dropout
        self.initial = nn.Sequential(nn.Conv3d(6, w, 1), _act(), nn.Dropout(p))

        def irfe() -> nn.Module:
            return nn.Sequential(nn.Conv3d(w, w, (m, 1, 1), padding=(m // 2, 0, 0)), _act(), nn.Dropout(p))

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
            nn.Conv2d(w, w, 1), _act(), nn.Conv2d(w, w, 1), _act(), nn.Conv2d(w, 3, 1)
        )

    #: Run the 3-D convolutions as the equal 2-D ones in PyTorch (about 1.4x faster on CPUs);
    #: ONNX export always writes the 3-D graph of the contract.
    fast_2d: bool = True

    def _features_2d(self, x: torch.Tensor) -> torch.Tensor:
        """Stages up to the max over images, with 2-D convolutions and the same parameters.

        ``x [B, Q, 6, H, W]`` -> ``[B, C, H, W]``. Features stay ``[B*Q, C, H, W]``; an IRFE
        block sees them as ``[B, C, Q, H*W]`` with an ``(M, 1)`` kernel, an IAFE block as
        ``[B*Q, C, H, W]`` with an ``N x N`` kernel, which is what the (M,1,1) and (1,N,N)
        3-D convolutions compute.
        """
        b, q, c6, h, w = x.shape
        y = x.reshape(b * q, c6, h, w)

        def conv(mod: nn.Conv3d, y: torch.Tensor, **kw) -> torch.Tensor:
            wt = mod.weight
            return F.conv2d(y, wt.reshape(wt.shape[0], wt.shape[1], -1, wt.shape[-1]) if wt.shape[2] > 1
                            else wt[:, :, 0], mod.bias, **kw)

        def run(seq: nn.Sequential, y: torch.Tensor) -> torch.Tensor:
            mod = seq[0]
            kq, kh, _ = mod.kernel_size
            if kq > 1:  # inter-frame: along the image axis
                c = y.shape[1]
                z = y.reshape(b, q, c, h * w).transpose(1, 2)
                z = conv(mod, z, padding=(kq // 2, 0))
                y = z.transpose(1, 2).reshape(b * q, -1, h, w)
            else:
                y = conv(mod, y, padding=kh // 2)
            for m in seq[1:]:
                y = m(y)
            return y

        y = run(self.initial, y)
        for blk in self.blocks:
            y = run(blk, y)
        return torch.amax(y.reshape(b, q, -1, h, w), dim=1)

    def forward(self, images: torch.Tensor, lights: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        # Lighting map: the light direction in every pixel, zeroed on the background if masked.
        lmap = lights.unsqueeze(-1).unsqueeze(-1)  # [B, Q, 3, 1, 1]
        if self.config.mask:
            lmap = lmap * mask.unsqueeze(1)  # [B, Q, 3, H, W]
        else:
            # Same broadcast with a mask of ones; keeps `mask` an input with plain Mul/Add.
            lmap = lmap * (mask * 0.0 + 1.0).unsqueeze(1)
        x = torch.cat([images, lmap], dim=2)  # [B, Q, 6, H, W]
        if torch.onnx.is_in_onnx_export() or not self.fast_2d:
            x = x.transpose(1, 2)  # [B, 6, Q, H, W]
            x = self.initial(x)
            x = self.blocks(x)
            x = torch.amax(x, dim=2)  # [B, C, H, W]
        else:
            x = self._features_2d(x)
        x = self.head(x)
        # L2 normalisation as ReduceL2 + Add + Div (all within tract-onnx's operators).
        return x / (torch.linalg.vector_norm(x, dim=1, keepdim=True) + 1e-12)


def count_parameters(model: nn.Module) -> int:
    """Number of learnable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
