"""Shared pytest fixtures and paths."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("VBI_SHARED_DIR", REPO.parent / "shared"))
REFERENCE_DATA = SHARED / "reference-data"


def pytest_configure(config):
    config.addinivalue_line("markers", "ros: needs rclpy and real DDS")
    config.addinivalue_line("markers", "slow: takes more than a few seconds")


@pytest.fixture(scope="session")
def reference_data() -> Path:
    if not REFERENCE_DATA.is_dir():
        pytest.skip(f"shared reference data not found at {REFERENCE_DATA}")
    return REFERENCE_DATA
