"""The reference network: a ResNet18 encoder and one decoder per external view, or one for the whole body.

``target="views"`` (the paper's): one decoder per external view, each predicting what its view
captured. ``target="body"``: one decoder, named ``all`` (``BODY_DECODER``), predicting the whole
body in the body frame; ``views`` still names the dataset's views, which its loss and the scoring
place it in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import torch
from torch import nn

from softprop_data.models.decoders import make_decoder
from softprop_data.models.encoder import ResNet18Encoder

__all__ = ["BODY_DECODER", "TARGETS", "ModelConfig", "ShapeNetwork", "count_parameters"]

TARGETS = ("views", "body")
BODY_DECODER = "all"
"""The whole-body decoder's name: the submission's ``/views/all``."""


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild a network; stored as JSON beside its weights."""

    model: str  # "deepsoro" (improved decoder), "foldingnet" (original) or "residual" (p = g + f(l(g) + c))
    views: tuple[str, ...]
    channels: int
    latent: int = 512
    image_size: tuple[int, int] = (64, 64)  # width, height
    prototype: str = "grid"
    project: bool = False
    extra: dict[str, Any] = field(default_factory=dict)
    target: str = "views"  # "views": a decoder per view; "body": one decoder for the whole body

    @property
    def outputs(self) -> tuple[str, ...]:
        """The decoders' names: the views, or ``BODY_DECODER`` alone."""
        return (BODY_DECODER,) if self.target == "body" else self.views

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "views": list(self.views), "image_size": list(self.image_size)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        return cls(
            model=str(data["model"]),
            views=tuple(str(view) for view in data["views"]),
            channels=int(data["channels"]),
            latent=int(data["latent"]),
            image_size=(int(data["image_size"][0]), int(data["image_size"][1])),
            prototype=str(data["prototype"]),
            project=bool(data.get("project", False)),
            extra=dict(data.get("extra", {})),
            target=str(data.get("target", "views")),
        )


def _module_key(view: str) -> str:
    # ModuleDict keys cannot contain dots; view names may
    return view.replace(".", "_")


class ShapeNetwork(nn.Module):
    """Images (B, 3 x cameras, H, W) to one (B, P, 3) cloud per output (``config.outputs``), normalised units."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = ResNet18Encoder(config.channels, config.latent, config.project)
        self.decoders = nn.ModuleDict(
            {_module_key(name): make_decoder(config.model, config.latent) for name in config.outputs}
        )

    def decoder(self, view: str) -> nn.Module:
        return self.decoders[_module_key(view)]

    def forward(
        self, images: torch.Tensor, prototype: torch.Tensor, views: Sequence[str] | None = None
    ) -> dict[str, torch.Tensor]:
        codes = self.encoder(images)
        return {view: self.decoder(view)(codes, prototype) for view in (views or self.config.outputs)}


def count_parameters(module: nn.Module) -> int:
    return sum(parameter.numel() for parameter in module.parameters())
