"""Point-cloud decoders: the paper's improved FoldingNet, p = f(l(g) + c), and the original.

Improved (DeepSoRo): l is an MLP 3 -> 256 -> K over the prototype points g, f an MLP
K -> 512 -> 512 -> 3 applied to l(g) + c for the latent code c of a frame. f's first layer is
linear, so W1 (c + l(g)) + b1 = W1 c + (W1 l(g) + b1): the bracket does not depend on the
images, so it is computed once per prototype (and cached for inference, ``cache``), and only
W1 c is computed per frame. The result is the same function, computed in another order.

Original (FoldingNet): two folds, each an MLP over [c, x] concatenated: (K + 3) -> 512 -> 512 -> 3
from the prototype, then (K + 3) -> 512 -> 512 -> 3 from the first fold's output.

Residual (``--model residual``): the improved decoder's network as an offset from the prototype point,
p = g + f(l(g) + c), for the body's rest surface as g. f's last layer starts at zero (weights and bias),
so the untrained network predicts the rest shape and training starts from there.
"""

from __future__ import annotations

import itertools

import torch
from torch import nn

__all__ = ["DECODERS", "FoldingNetDecoder", "ImprovedFoldingDecoder", "ResidualFoldingDecoder", "make_decoder"]

DECODERS = ("deepsoro", "foldingnet", "residual")


def _mlp(*sizes: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for index, (inputs, outputs) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(inputs, outputs))
        if index < len(sizes) - 2:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class ImprovedFoldingDecoder(nn.Module):
    """(B, K) codes and (P, 3) prototype points to (B, P, 3) points: p = f(l(g) + c)."""

    def __init__(self, latent: int = 512, hidden: int = 512, lift_hidden: int = 256) -> None:
        super().__init__()
        self.lift = _mlp(3, lift_hidden, latent)
        self.first = nn.Linear(latent, hidden)  # f's first layer, W1 and b1
        # in place: the sum W1 c + term is a fresh tensor that nothing else reads
        self.rest = nn.Sequential(
            nn.ReLU(inplace=True), nn.Linear(hidden, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 3)
        )
        self._cached_prototype: torch.Tensor | None = None
        self._cached_term: torch.Tensor | None = None

    def prototype_term(self, prototype: torch.Tensor) -> torch.Tensor:
        """W1 l(g) + b1 for every prototype point: (P, hidden)."""
        return self.first(self.lift(prototype))  # type: ignore[no-any-return]

    def forward(self, codes: torch.Tensor, prototype: torch.Tensor) -> torch.Tensor:
        term = self._cached_term if prototype is self._cached_prototype else None
        if term is None:
            term = self.prototype_term(prototype)
        hidden = nn.functional.linear(codes, self.first.weight)[:, None, :] + term[None]
        return self.rest(hidden)  # type: ignore[no-any-return]

    def forward_plain(self, codes: torch.Tensor, prototype: torch.Tensor) -> torch.Tensor:
        """The formula as written, f(l(g) + c), with nothing factored or cached (the reference)."""
        return self.rest(self.first(self.lift(prototype)[None] + codes[:, None, :]))  # type: ignore[no-any-return]

    def cache(self, prototype: torch.Tensor | None) -> None:
        """Keep W1 l(g) + b1 for ``prototype`` (inference only: it is stale once weights change)."""
        if prototype is None:
            self._cached_prototype = self._cached_term = None
            return
        with torch.no_grad():
            self._cached_term = self.prototype_term(prototype)
        self._cached_prototype = prototype

    def train(self, mode: bool = True) -> ImprovedFoldingDecoder:
        if mode:
            self.cache(None)
        return super().train(mode)


class ResidualFoldingDecoder(ImprovedFoldingDecoder):
    """The improved decoder as an offset from the prototype: p = g + f(l(g) + c), f's last layer zero at first."""

    def __init__(self, latent: int = 512, hidden: int = 512, lift_hidden: int = 256) -> None:
        super().__init__(latent, hidden, lift_hidden)
        last = self.rest[-1]
        assert isinstance(last, nn.Linear)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)

    def forward(self, codes: torch.Tensor, prototype: torch.Tensor) -> torch.Tensor:
        return prototype[None] + super().forward(codes, prototype)

    def forward_plain(self, codes: torch.Tensor, prototype: torch.Tensor) -> torch.Tensor:
        return prototype[None] + super().forward_plain(codes, prototype)


class FoldingNetDecoder(nn.Module):
    """The original FoldingNet decoder: the code concatenated to the points, folded twice."""

    def __init__(self, latent: int = 512, hidden: int = 512) -> None:
        super().__init__()
        self.fold1 = _mlp(latent + 3, hidden, hidden, 3)
        self.fold2 = _mlp(latent + 3, hidden, hidden, 3)

    def forward(self, codes: torch.Tensor, prototype: torch.Tensor) -> torch.Tensor:
        batch, points = codes.shape[0], prototype.shape[0]
        tiled = codes[:, None, :].expand(batch, points, codes.shape[1])
        folded = self.fold1(torch.cat([tiled, prototype[None].expand(batch, points, 3)], dim=2))
        return self.fold2(torch.cat([tiled, folded], dim=2))  # type: ignore[no-any-return]


def make_decoder(kind: str, latent: int) -> nn.Module:
    if kind == "deepsoro":
        return ImprovedFoldingDecoder(latent)
    if kind == "foldingnet":
        return FoldingNetDecoder(latent)
    if kind == "residual":
        return ResidualFoldingDecoder(latent)
    raise ValueError(f"unknown decoder {kind!r}; use one of {', '.join(DECODERS)}")
