"""Fast marching on a band of tiles (planner.methods.band) and the banded lower-bound estimate.

The band's marcher against skfmm's second-order solve on whole grids, against the closed form on a
constant map, the band against every tile (the same value at the start when the band holds the
near-optimal routes), and the banded estimate against the full-grid estimate within their stated errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenario_helpers import constant_scenario

import planner.bounds as bounds
from planner.methods.band import BAND_BYTES_PER_NODE, band_from_fields, cost_to_go_on_band
from planner.methods.fields import cost_to_come, cost_to_go
from planner.model.scenario import load_scenario


def _start_value(sc, field) -> float:
    return float(field.at_xy(np.array(sc.start[0]), np.array(sc.start[1])))


def _fields(sc, h: float = 0.4):
    return cost_to_come(sc, h), cost_to_go(sc, h)


@pytest.mark.parametrize("name", ["paper-2-obstacles", "hard-maze"])
def test_every_tile_agrees_with_skfmm_second_order(name):
    """Measured 3.3e-4 and 3.8e-4 relative at 0.1 m (different starts of the front on the goal circle);
    1e-3 asserted."""
    sc = load_scenario(name)
    come, go = _fields(sc)
    band = band_from_fields(come, go, np.inf, sc, 0.1)
    assert band.area_fraction == 1.0
    ours = cost_to_go_on_band(sc, band).at_xy(sc.start[0], sc.start[1])
    assert ours == pytest.approx(_start_value(sc, cost_to_go(sc, 0.1, order=2)), rel=1e-3)


def test_constant_map_gives_the_straight_line(tmp_path):
    """No obstacles, constant cost: T(start) = (alpha + C) (|start - goal| - r) / v, to second order."""
    sc = constant_scenario(tmp_path, half=20.0)
    come, go = _fields(sc)
    exact = (sc.alpha + 0.3) * (math.dist(sc.start[:2], sc.goal) - sc.goal_radius) / sc.car.speed
    errors = []
    for h in (0.2, 0.1, 0.05):
        value = cost_to_go_on_band(sc, band_from_fields(come, go, np.inf, sc, h)).at_xy(sc.start[0], sc.start[1])
        errors.append(abs(value - exact) / exact)
    assert errors[-1] < 2e-3
    assert errors[2] < errors[0]


@pytest.mark.parametrize("name", ["paper-1", "paper-2-obstacles", "hard-slalom"])
def test_band_gives_the_value_of_every_tile(name):
    """A band of routes within 1 % of the coarse value holds the optimal route: the value at the start is
    that of the solve on every tile, though the band stores only part of them (to round-off: the order in
    which equal values leave the heap differs; measured 4e-12 relative, 1e-9 asserted)."""
    sc = load_scenario(name)
    come, go = _fields(sc)
    limit = 1.01 * _start_value(sc, go)
    for h in (0.1, 0.05):
        band = band_from_fields(come, go, limit, sc, h)
        full = band_from_fields(come, go, np.inf, sc, h)
        assert band.nodes <= full.nodes  # the slalom's band is the whole field
        assert cost_to_go_on_band(sc, band).at_xy(sc.start[0], sc.start[1]) == pytest.approx(
            cost_to_go_on_band(sc, full).at_xy(sc.start[0], sc.start[1]), rel=1e-9
        )


def test_band_size_and_layout():
    sc = load_scenario("paper-1-obstacles")
    come, go = _fields(sc)
    band = band_from_fields(come, go, 1.01 * _start_value(sc, go), sc, 0.05, tile=32)
    assert band.nodes == band.slots * 32 * 32
    assert sorted(band.table[band.table >= 0]) == list(range(band.slots))
    x, y, inside = band.node_xy(np.arange(band.slots))
    assert x.shape == (band.slots, 32 * 32) and inside.any()
    assert np.all(x[inside] <= sc.workspace.xmax + 1e-9) and np.all(y[inside] <= sc.workspace.ymax + 1e-9)
    assert band.area_fraction < 0.5 and BAND_BYTES_PER_NODE * band.nodes < 1e9
    with pytest.raises(ValueError, match="tile"):
        band_from_fields(come, go, 1.0, sc, 0.05, tile=1)
    with pytest.raises(ValueError, match="coarse fields"):
        band_from_fields(come, cost_to_go(sc, 0.2), 1.0, sc, 0.05)


@pytest.mark.parametrize("name", ["paper-2-obstacles", "hard-maze", "hard-pocket"])
def test_banded_estimate_agrees_with_the_full_grid(name):
    """Measured differences 1.5e-3 and 8.4e-4 (cost x s) against stated errors of about 4e-2 and 0.12."""
    sc = load_scenario(name)
    full = bounds.lower_bound_estimate(sc)[0]
    banded, fields = bounds.banded_bound_estimate(sc)
    assert banded.band is not None and full.band is None
    assert banded.resolutions == full.resolutions == bounds.BOUND_RESOLUTIONS_M
    assert 0.0 < banded.band["share"] < 1.0
    assert list(fields) == [banded.band["coarse_resolution_m"]]
    assert abs(banded.chosen - full.chosen) <= banded.error + full.error


def test_large_fields_get_the_banded_estimate(monkeypatch):
    """Where the whole grid at the default spacings is above the node cap, the default estimate is banded
    (the cap lowered, so that a 90 m field stands for a 1 km one), its band's fine grid under the cap."""
    sc = load_scenario("paper-3-obstacles")
    full = bounds.lower_bound_estimate(sc)[0]
    monkeypatch.setattr(bounds, "BOUND_MAX_NODES", 1.5e6)
    monkeypatch.setattr(bounds, "BAND_MAX_NODES", 1.5e6)
    est = bounds.lower_bound_estimate(sc)[0]
    assert est.band is not None and est.band["nodes"] <= 1.5e6
    assert est.resolutions[1] >= bounds.BOUND_RESOLUTIONS_M[1]
    assert abs(est.chosen - full.chosen) <= est.error + full.error
    report = bounds.reference_report(sc, lattice=False, diagnose_heading=False)
    assert report["lower_bound"]["band"]["share"] == est.band["share"]
    assert report["lower_bound"]["chosen"] == est.chosen
