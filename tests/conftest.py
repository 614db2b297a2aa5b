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
