"""The ``synthetic-survey`` map source and the built-in large-field set ``field``.

A synthetic survey is a measurements file generated at build time: its map must be the map of the same
survey written to a file, its sizes are estimated before anything is allocated, and bad keys are one line.
The field set's square-kilometre maps build (field-survey's million-measurement fit and SKI solve once per
test session; the cache serves every later test) and are what the scenarios say.
"""

from __future__ import annotations

import dataclasses
import math
import tracemalloc

import numpy as np
import pytest
from scenario_helpers import scenario_dict

from planner.maps.sizes import costmap_estimates
from planner.maps.source import build_costmap
from planner.maps.spec import CostMapSpec
from planner.maps.synthetic import field_lattice, survey_bytes, synthetic_survey
from planner.model.scenario import ScenarioError, load_scenario, parse_scenario, scenario_sets
from planner.util import sizes as limits
from sim.app.cli import main

WORKSPACE = (-20.0, 20.0, -15.0, 15.0)


def survey_spec(**kw) -> CostMapSpec:
    base = dict(source="synthetic-survey", resolution=0.25, sigma_f2=1.0, length_scale2=4.0, noise_var=0.01)
    base |= dict(seed=5, sites="lawnmower", site_spacing=2.0, n_sites=3000, restarts=2)
    return CostMapSpec(**(base | kw))


@pytest.mark.parametrize("n, fit", [(600, True), (3000, True), (3000, False)])
def test_synthetic_map_is_the_map_of_the_same_survey_read_from_a_file(n, fit, tmp_path):
    """The exact GP (600), the scalable one (3000), fitted or with the true hyperparameters: the map of the
    generated survey equals, bit for bit, the map of that survey saved as a measurements file."""
    spec = survey_spec(n_sites=n, fit=fit)
    sv = synthetic_survey(n, WORKSPACE, 1.0, 4.0, 0.01, np.random.default_rng(5), line_spacing=2.0)
    path = tmp_path / "survey.npz"
    np.savez(path, x=sv.points[:, 0], y=sv.points[:, 1], value=sv.values)
    hyper = {} if fit else dict(sigma_f2=1.0, length_scale2=4.0, noise_var=0.01)
    as_file = CostMapSpec(source="measurements", file=str(path), resolution=0.25, seed=5, restarts=2, **hyper)
    if not fit:
        assert as_file.regression_hyperparameters == spec.regression_hyperparameters
    a = build_costmap(spec, WORKSPACE, use_cache=False)
    b = build_costmap(as_file, WORKSPACE, use_cache=False)
    np.testing.assert_array_equal(a.grid, b.grid)
    assert a.value_range == pytest.approx((0.0, 1.0))


def test_synthetic_map_recovers_the_true_field():
    """With the true hyperparameters, a dense survey's map follows the drawn field: correlation over the
    workspace's nodes 0.9977 measured (asserted 0.99) for 20 000 measurements on lines 1 m apart."""
    spec = survey_spec(n_sites=20_000, site_spacing=1.0, fit=False, resolution=0.5)
    cmap = build_costmap(spec, WORKSPACE, use_cache=False)
    sv = synthetic_survey(20_000, WORKSPACE, 1.0, 4.0, 0.01, np.random.default_rng(5), line_spacing=1.0)
    from planner.maps.costmap import CostMap

    truth = CostMap(sv.field, (sv.xs[0], sv.xs[-1], sv.ys[0], sv.ys[-1]))
    xs = np.linspace(WORKSPACE[0], WORKSPACE[1], 81)
    ys = np.linspace(WORKSPACE[2], WORKSPACE[3], 61)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    assert np.corrcoef(cmap(pts), truth(pts))[0, 1] > 0.99


def test_synthetic_survey_memory_is_as_estimated():
    """tracemalloc's peak of generating a survey against :func:`survey_bytes` (within 1 % measured; 5 %
    asserted), for a field-dominated and a survey-dominated case."""
    for n, extent in ((2_000, (0.0, 80.0, 0.0, 60.0)), (400_000, (0.0, 20.0, 0.0, 20.0))):
        tracemalloc.start()
        try:
            base = tracemalloc.get_traced_memory()[0]
            sv = synthetic_survey(n, extent, 1.0, 4.0, 0.01, np.random.default_rng(0))
            peak = tracemalloc.get_traced_memory()[1] - base
        finally:
            tracemalloc.stop()
        del sv
        assert peak == pytest.approx(survey_bytes(n, extent, 4.0), rel=0.05), (n, extent)


def test_synthetic_survey_sizes_are_checked_before_anything_is_built():
    """The field lattice counts against grid_nodes (key costmap.length_scale2), the survey against
    measurements (costmap.n_sites), the scalable GP's lattice against ski_nodes; too large is refused."""
    spec = survey_spec(n_sites=6_000_000)
    ests = {e.limit: e for e in costmap_estimates(spec, WORKSPACE)}
    xs, ys = field_lattice(WORKSPACE, 4.0)
    assert ests["measurements"].count == 6_000_000 and ests["measurements"].key == "costmap.n_sites"
    assert ests["ski_nodes"].count == (4096**2)  # a fitted length scale: the largest lattice the solver builds
    (field,) = [
        e for e in costmap_estimates(spec, WORKSPACE) if e.limit == "grid_nodes" and e.key != "costmap.resolution"
    ]
    assert field.key == "costmap.length_scale2" and field.count == len(xs) * len(ys)
    with pytest.raises(limits.SizeLimitError, match="limits.measurements"):
        limits.check(costmap_estimates(spec, WORKSPACE), None, "s.toml")
    tiny = survey_spec(length_scale2=1e-6, n_sites=100)
    with pytest.raises(limits.SizeLimitError, match="limits.grid_nodes"):
        limits.check(costmap_estimates(tiny, (-500.0, 500.0, -500.0, 500.0)), None, "s.toml")
    given = survey_spec(fit=False)
    (ski,) = [e for e in costmap_estimates(given, WORKSPACE) if e.limit == "ski_nodes"]
    assert ski.count < 4096**2  # the true length scale gives the lattice itself


@pytest.mark.parametrize(
    "costmap, key, words",
    [
        ({"sites": "lattice"}, "costmap.sites", 'expected "lawnmower" or "uniform"'),
        ({"n_sites": 0}, "costmap.n_sites", "must be > 0"),
        ({"site_spacing": -2.0}, "costmap.site_spacing", "must be > 0"),
        ({"file": "survey.npz"}, "costmap.file", 'not used by source "synthetic-survey"'),
        ({"solver": "fast"}, "costmap.solver", "expected"),
        ({"fit": "yes"}, "costmap.fit", "expected true or false"),
    ],
)
def test_bad_synthetic_survey_keys_are_one_line(costmap, key, words):
    data = scenario_dict(costmap={"source": "synthetic-survey", "n_sites": 500} | costmap)
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data, "s.toml")
    assert err.value.key == key and words in str(err.value) and "\n" not in str(err.value)


def test_fit_is_refused_for_other_sources():
    with pytest.raises(ScenarioError, match='costmap.fit: only used by source "synthetic-survey"'):
        parse_scenario(scenario_dict(costmap={"source": "gp-prior", "fit": False}), "s.toml")


def test_bad_synthetic_survey_from_the_command_line(tmp_path, capsys):
    """A survey too large for the limits: one line naming the file and key, exit 2, nothing written."""
    from test_scenario import _toml

    data = scenario_dict(costmap={"source": "synthetic-survey", "n_sites": 9_000_000})
    (tmp_path / "s.toml").write_text(_toml(data))
    out = tmp_path / "plan.json"
    assert main(["plan", str(tmp_path / "s.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "costmap.n_sites" in err and "s.toml" in err
    assert not out.exists()


def test_the_field_set():
    """Two square-kilometre scenarios: a synthetic million-measurement survey and a real elevation model."""
    assert scenario_sets()["field"] == ["field-dem", "field-survey"]
    survey, dem = load_scenario("field-survey"), load_scenario("field-dem")
    for sc in (survey, dem):
        x0, x1, y0, y1 = sc.workspace.extent
        assert 990 <= x1 - x0 <= 1000 and 990 <= y1 - y0 <= 1000
        assert len(sc.world.obstacles) >= 30
        assert math.dist(sc.start[:2], sc.goal) > 1000  # across the field
        sc.check_sizes(costmap_estimates(sc.costmap_spec, sc.workspace.extent))
    spec = survey.costmap_spec
    assert (spec.source, spec.n_sites, spec.sites, spec.fit) == ("synthetic-survey", 1_000_000, "lawnmower", True)
    assert dem.terrain is not None and dem.terrain.scale == pytest.approx(1 / 30)
    assert dataclasses.replace(dem.costmap_spec, file=None).source == "raster"


def test_field_survey_map_builds_and_learns_the_prior():
    """The 1 km map of a million measurements: normalised on its 0.5 m grid, hyperparameters learned near the
    truth (sigma_f^2 1.027, sigma_l^2 4.149 m^2, noise 0.0119 measured against 1, 4, 0.01), within 2e-2
    (measured 9.8e-3) of its SKI posterior mean between nodes."""
    sc = load_scenario("field-survey")
    cmap = sc.costmap
    assert cmap.grid.shape == (2001, 2001) and cmap.value_range == pytest.approx((0.0, 1.0))
    hyper = cmap.model.hyper
    assert hyper.sigma_f2 == pytest.approx(1.0, rel=0.1)
    assert hyper.length_scale2 == pytest.approx(4.0, rel=0.1)
    assert hyper.noise_var == pytest.approx(0.01, rel=0.3)
    assert cmap.interpolation_error(np.random.default_rng(0), 5000) < 2e-2
