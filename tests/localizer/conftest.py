"""The session's calibration (the cache directory is set up by tests/conftest.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mechalab.services.localizer.calibration import Calibration, load_or_calibrate


@pytest.fixture(scope="session")
def calibration(calibration_dir: Path) -> Calibration:
    return load_or_calibrate()
