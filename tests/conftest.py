"""Shared fixtures. Area-specific fixtures live in the test modules that use them."""

from __future__ import annotations

from pathlib import Path

import pytest

from armcal.cell_config import ROOT as CELL_CONFIG_ROOT


@pytest.fixture
def edv6007():
    """The shipped nominal EDV6007 model."""
    from armcal.cell_config import load_robot

    return load_robot(CELL_CONFIG_ROOT / "robots" / "edv6007.yaml")


@pytest.fixture
def cell_config_root() -> Path:
    return CELL_CONFIG_ROOT


@pytest.fixture(scope="session")
def layout():
    """The shipped default board (57 x 37 squares of 20 mm, 4 x 9 windows)."""
    from armcal.calibration.vision.board import board_from_dict
    from armcal.cell_config import load_yaml

    return board_from_dict(load_yaml(CELL_CONFIG_ROOT / "boards" / "default.yaml"), "default.yaml")


@pytest.fixture(scope="session")
def camera():
    """The simulated cell's 1920x1080, 120 deg camera."""
    from armcal.calibration.vision.camera_model import CameraModel
    from armcal.cell_config import load_yaml

    return CameraModel.from_dict(load_yaml(CELL_CONFIG_ROOT / "cameras" / "sim-1080p-120.yaml"), "sim")
