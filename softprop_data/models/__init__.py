"""Reference models in plain torch: the DeepSoRo network and the original FoldingNet decoder.

A ResNet18 encoder maps the internal images (3 x cameras channels) to a latent code; one
decoder per external view folds a prototype into that view's cloud (or one decoder, for the
whole body: ``target="body"``, where the residual decoder offsets the body's rest surface). ``train`` fits them with
the paper's multi-view Chamfer loss, ``predict`` writes a submission, ``bench_network`` times
inference like the paper's Table II and ``ablate`` reproduces Tables III and IV.
torch is the optional ``[models]`` extra: nothing outside this subpackage imports it.
"""

from __future__ import annotations

from softprop_data.models.ablate import ablate
from softprop_data.models.bench import BenchRow, bench_network
from softprop_data.models.checkpoint import load_network
from softprop_data.models.data import FrameDataset, collate_frames, make_loader
from softprop_data.models.decoders import FoldingNetDecoder, ImprovedFoldingDecoder, ResidualFoldingDecoder
from softprop_data.models.encoder import ResNet18Encoder
from softprop_data.models.errors import CheckpointError, ModelError
from softprop_data.models.network import ModelConfig, ShapeNetwork
from softprop_data.models.predict import predict
from softprop_data.models.train import TrainConfig, train

__all__ = [
    "BenchRow",
    "CheckpointError",
    "FoldingNetDecoder",
    "FrameDataset",
    "ImprovedFoldingDecoder",
    "ModelConfig",
    "ModelError",
    "ResNet18Encoder",
    "ResidualFoldingDecoder",
    "ShapeNetwork",
    "TrainConfig",
    "ablate",
    "bench_network",
    "collate_frames",
    "load_network",
    "make_loader",
    "predict",
    "train",
]
