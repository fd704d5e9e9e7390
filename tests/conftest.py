"""Fixtures shared by every test."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from builders import write_dataset


@pytest.fixture
def dataset_path(tmp_path: Path) -> Path:
    path = tmp_path / "two-sessions.h5"
    write_dataset(path)
    return path


@pytest.fixture
def dataset_factory(tmp_path: Path) -> Callable[..., Path]:
    def build(name: str = "data.h5", **options: Any) -> Path:
        path = tmp_path / name
        write_dataset(path, **options)
        return path

    return build
