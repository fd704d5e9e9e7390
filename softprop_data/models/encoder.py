"""ResNet18 in plain torch: images stacked as channels (3 x cameras) to a K-d latent code.

The layer names match torchvision's ``resnet18`` so its state dicts load (``load_torchvision``),
with the first convolution widened to the camera count and the classifier replaced by an
optional linear map to K (the paper's Table IV); without it K is ResNet18's 512.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import nn

__all__ = ["RESNET_FEATURES", "ResNet18Encoder"]

RESNET_FEATURES = 512
"""The width of ResNet18's pooled features: the latent size without a projection."""


class BasicBlock(nn.Module):
    def __init__(self, inputs: int, outputs: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(inputs, outputs, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(outputs)
        self.conv2 = nn.Conv2d(outputs, outputs, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(outputs)
        self.relu = nn.ReLU(inplace=True)
        self.downsample: nn.Module | None = None
        if stride != 1 or inputs != outputs:
            self.downsample = nn.Sequential(nn.Conv2d(inputs, outputs, 1, stride, bias=False), nn.BatchNorm2d(outputs))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        return self.relu(self.bn2(self.conv2(out)) + identity)  # type: ignore[no-any-return]


def _layer(inputs: int, outputs: int, stride: int) -> nn.Sequential:
    return nn.Sequential(BasicBlock(inputs, outputs, stride), BasicBlock(outputs, outputs, 1))


class ResNet18Encoder(nn.Module):
    """(B, channels, H, W) images in [0, 1] to (B, latent) codes; any H, W >= 16."""

    def __init__(self, channels: int = 3, latent: int = 512, project: bool = False) -> None:
        super().__init__()
        self.channels = channels
        self.latent = latent
        self.conv1 = nn.Conv2d(channels, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        self.layer1 = _layer(64, 64, 1)
        self.layer2 = _layer(64, 128, 2)
        self.layer3 = _layer(128, 256, 2)
        self.layer4 = _layer(256, 512, 2)
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        # a latent size other than ResNet18's 512 needs the linear map to K; at 512 it is optional
        self.fc: nn.Module = (
            nn.Linear(RESNET_FEATURES, latent) if project or latent != RESNET_FEATURES else nn.Identity()
        )

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(images))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return self.fc(torch.flatten(self.avgpool(x), 1))  # type: ignore[no-any-return]

    def load_torchvision(self, state: Mapping[str, torch.Tensor]) -> list[str]:
        """Load a torchvision ``resnet18`` state dict; returns the keys left at their initial values.

        The first convolution's RGB filters are tiled over the cameras (divided by their count,
        so a uniform input gives the same response); ``fc`` is never loaded.
        """
        own = self.state_dict()
        loaded = {}
        for key, value in state.items():
            if key.startswith("fc.") or key not in own:
                continue
            if key == "conv1.weight" and value.shape[1] != self.channels:
                repeats = -(-self.channels // value.shape[1])
                value = value.repeat(1, repeats, 1, 1)[:, : self.channels] * (value.shape[1] / self.channels)
            if own[key].shape != value.shape:
                continue
            loaded[key] = value
        self.load_state_dict(loaded, strict=False)
        return sorted(set(own) - set(loaded))
