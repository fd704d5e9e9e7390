"""Presets keep their bytes: scaled v2 presets simulated against goldens made before the renderer changed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from goldens import load_goldens, simulate_golden

from softprop_data.simulate import parallel

GOLDENS = Path(__file__).parents[1] / "data"
V2_GOLDENS = load_goldens(GOLDENS / "goldens-v2.json")
V3_GOLDENS = load_goldens(GOLDENS / "goldens-v3.json")


def assert_matches(digests: dict[str, str], golden: dict[str, Any]) -> None:
    """The fingerprint, every array and attribute (truth, pixel classes, clouds, images), and the file's bytes."""
    assert digests["fingerprint"] == golden["fingerprint"]
    assert digests["content"] == golden["content"]
    assert digests["file"] in golden["file"]


@pytest.mark.parametrize("preset", sorted(V2_GOLDENS))
def test_a_scaled_v2_preset_writes_the_content_and_bytes_pinned_before_the_faster_renderer(
    preset: str, tmp_path: Path
) -> None:
    assert_matches(simulate_golden(preset, tmp_path / f"{preset}.h5"), V2_GOLDENS[preset])


def test_sessions_rendered_in_worker_processes_write_the_same_bytes_as_one_process(tmp_path: Path) -> None:
    # finger-v2: the quickest preset to render; the workers are what is tested
    assert_matches(simulate_golden("finger-v2", tmp_path / "finger.h5", workers=2), V2_GOLDENS["finger-v2"])


def test_sessions_of_uneven_shares_rendered_in_more_processes_than_cpus_write_the_same_bytes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # seven sessions on two CPUs: the first alone in a third process (free to start here, so even 4 frames do)
    monkeypatch.setattr(parallel, "STARTUP_FRAMES", 0.0)
    assert parallel.session_shares([4] * 7, 2) == [[0], [1, 3, 5], [2, 4, 6]]
    assert_matches(simulate_golden("finger-v2", tmp_path / "finger.h5", workers=2), V2_GOLDENS["finger-v2"])


@pytest.mark.parametrize("preset", sorted(V3_GOLDENS))
def test_a_scaled_v3_preset_writes_the_content_and_bytes_pinned_when_it_was_published(
    preset: str, tmp_path: Path
) -> None:
    assert_matches(simulate_golden(preset, tmp_path / f"{preset}.h5"), V3_GOLDENS[preset])
