"""The reference network's parts: encoder, decoders, prototypes and the multi-view Chamfer loss."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from softprop_data.models.decoders import FoldingNetDecoder, ImprovedFoldingDecoder
from softprop_data.models.encoder import ResNet18Encoder
from softprop_data.models.loss import chamfer_distance, multiview_chamfer
from softprop_data.models.network import ModelConfig, ShapeNetwork, count_parameters
from softprop_data.models.prototypes import make_prototype
from softprop_data.records.dataset import Body, Normalization

TORCHVISION_KEYS = ("conv1.weight", "bn1.running_mean", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight")


@pytest.mark.parametrize(("cameras", "latent"), [(1, 512), (5, 512), (5, 64)])
def test_the_encoder_maps_stacked_cameras_to_a_latent_code(cameras: int, latent: int) -> None:
    encoder = ResNet18Encoder(3 * cameras, latent).eval()
    assert encoder(torch.rand(2, 3 * cameras, 32, 48)).shape == (2, latent)


def test_the_encoder_loads_a_torchvision_state_dict_tiling_rgb_filters_over_cameras() -> None:
    rgb = ResNet18Encoder(3)
    state = {**rgb.state_dict(), "fc.weight": torch.zeros(1000, 512), "fc.bias": torch.zeros(1000)}
    assert all(key in state for key in TORCHVISION_KEYS)  # torchvision's resnet18 names
    five = ResNet18Encoder(15)
    left = five.load_torchvision(state)
    assert left == []
    expected = state["conv1.weight"].repeat(1, 5, 1, 1) / 5
    torch.testing.assert_close(five.conv1.weight, expected)
    torch.testing.assert_close(five.layer3[1].bn2.running_var, state["layer3.1.bn2.running_var"])


def test_the_cached_decoder_matches_the_plain_formula() -> None:
    torch.manual_seed(0)
    decoder = ImprovedFoldingDecoder().eval()
    codes, prototype = torch.randn(3, 512), torch.from_numpy(make_prototype("grid", 400))
    with torch.no_grad():
        plain = decoder.forward_plain(codes, prototype)
        factored = decoder(codes, prototype)
        decoder.cache(prototype)
        cached = decoder(codes, prototype)
    torch.testing.assert_close(factored, plain, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(cached, plain, rtol=1e-5, atol=1e-5)


def test_training_mode_drops_the_cache_so_stale_terms_are_never_used() -> None:
    decoder = ImprovedFoldingDecoder()
    prototype = torch.from_numpy(make_prototype("grid", 16))
    decoder.eval()
    decoder.cache(prototype)
    decoder.train()
    with torch.no_grad():
        decoder.first.bias.add_(1.0)
        torch.testing.assert_close(
            decoder(torch.zeros(1, 512), prototype), decoder.forward_plain(torch.zeros(1, 512), prototype)
        )


@pytest.mark.parametrize("points", [1, 7, 10_000])
def test_decoders_decode_any_number_of_points(points: int) -> None:
    prototype = torch.from_numpy(make_prototype("half-cylinder", points))
    with torch.no_grad():
        for decoder in (ImprovedFoldingDecoder(64), FoldingNetDecoder(64)):
            assert decoder(torch.randn(2, 64), prototype).shape == (2, points, 3)


def test_the_improved_decoder_has_fewer_weights_than_the_original() -> None:
    improved, original = count_parameters(ImprovedFoldingDecoder()), count_parameters(FoldingNetDecoder())
    assert improved == (3 * 256 + 256) + (256 * 512 + 512) + 2 * (512 * 512 + 512) + (512 * 3 + 3)
    assert original == 2 * ((515 * 512 + 512) + (512 * 512 + 512) + (512 * 3 + 3))
    assert improved < 0.7 * original  # the paper: 0.5 M against 1.1 M


def test_the_paper_grid_is_100_by_100_in_the_unit_square() -> None:
    grid = make_prototype("grid", 10_000)
    assert grid.shape == (10_000, 3) and np.all(grid[:, 2] == 0)
    assert len(np.unique(grid[:, 0])) == 100 and grid[:, :2].min() == -1 and grid[:, :2].max() == 1


def test_the_body_prototype_is_normalised() -> None:  # the half cylinder: test_prototypes.py
    vertices = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0]], dtype=np.float32) + 100
    body = Body("tri", 10.0, vertices, rest_shape=vertices, rest_faces=np.array([[0, 1, 2]]))
    sampled = make_prototype("body", 500, body, Normalization(np.full(3, 100.0), 10.0))
    assert sampled.shape == (500, 3) and sampled.min() >= -1e-6 and sampled.max() <= 1 + 1e-6
    assert np.allclose(sampled[:, 2], 0) and np.all(sampled[:, 0] + sampled[:, 1] <= 1 + 1e-5)


def brute_chamfer(a: np.ndarray, b: np.ndarray) -> float:
    distances = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    return 0.5 * distances.min(axis=1).mean() + 0.5 * distances.min(axis=0).mean()


def test_the_chamfer_loss_is_the_papers_l2_definition_ignoring_padding() -> None:
    rng = np.random.default_rng(1)
    prediction = rng.normal(size=(2, 30, 3))
    truth = np.zeros((2, 25, 3))
    lengths = np.array([25, 12])
    for frame, length in enumerate(lengths):
        truth[frame, :length] = rng.normal(size=(length, 3))
        truth[frame, length:] = 100.0  # padding far away must not count
    got = chamfer_distance(torch.tensor(prediction), torch.tensor(truth), torch.tensor(lengths))
    expected = [brute_chamfer(prediction[f], truth[f, : lengths[f]]) for f in range(2)]
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-6)


def test_only_the_decoder_of_a_present_view_learns_from_a_frame() -> None:
    config = ModelConfig("deepsoro", ("front", "back"), channels=3, latent=16)
    network = ShapeNetwork(config)
    prototype = torch.from_numpy(make_prototype("grid", 9))
    images = torch.rand(2, 3, 16, 16)
    clouds, lengths = torch.rand(2, 2, 5, 3), torch.full((2, 2), 5)
    present = torch.tensor([[True, False], [True, False]])
    codes = network.encoder(images)
    loss = multiview_chamfer(
        codes, lambda view, subset: network.decoder(view)(subset, prototype), clouds, lengths, present, config.views
    )
    loss.backward()
    assert network.decoder("front").first.weight.grad is not None
    assert network.decoder("back").first.weight.grad is None


@pytest.mark.parametrize("views", [("kinect0",), ("kinect0", "kinect1")])
def test_the_network_gives_one_cloud_per_view(views: tuple[str, ...]) -> None:
    network = ShapeNetwork(ModelConfig("foldingnet", views, channels=6, latent=32)).eval()
    prototype = torch.from_numpy(make_prototype("grid", 50))
    with torch.no_grad():
        clouds = network(torch.rand(3, 6, 16, 16), prototype)
    assert sorted(clouds) == sorted(views) and all(cloud.shape == (3, 50, 3) for cloud in clouds.values())
