"""Shared test setup: a private cost-map cache per test session, and small scenario fixtures."""

from __future__ import annotations

import os
import tempfile

import numpy as np
import pytest
from scenario_helpers import scenario_dict

# `world` serves the MuJoCo tests; viewer_checks the viewers' recording and screenshots; dask_fixtures a
# Dask cluster on the loopback
pytest_plugins = ["sim_fixtures", "viewer_checks", "dask_fixtures"]

_CACHE = tempfile.mkdtemp(prefix="costaware-test-cache-")
os.environ.setdefault("COSTAWARE_CACHE_DIR", _CACHE)


@pytest.fixture
def constant_map_dict(tmp_path):
    """Scenario dict on a constant raster map C_map = 0.5 (bilinear, not normalised), no obstacles."""
    path = tmp_path / "const.npy"
    np.save(path, np.full((21, 21), 0.5))
    data = scenario_dict(
        obstacles=None, costmap={"source": "raster", "file": str(path), "interpolation": "bilinear", "normalize": False}
    )
    return data
