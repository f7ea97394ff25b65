"""Measurement files: CSV (fast path and line-by-line reference), .npy and .npz; their one-line errors."""

from __future__ import annotations

import numpy as np
import pytest
from scenario_helpers import scenario_dict

from planner.maps.readers import _read_csv_lines, _read_csv_measurements, read_measurements
from planner.maps.spec import MapSourceError
from planner.model.scenario import _dump_toml
from sim.app.cli import main


def _toml(data: dict) -> str:
    return _dump_toml({"description": "", **data})


GOOD_CSV = {
    "plain": "0,0,1\n1,0,2\n0,1,3\n",
    "header": "x,y,value\n0,0,1\n1,0,2\n0,1,3\n",
    "comments and blanks": "# a survey\n\nx,y,value\n0,0,1  # first\n\n1,0,2\n# gap\n0,1,3\n",
    "crlf and spaces": "x, y, value\r\n 0, 0, 1\r\n1 ,0 ,2\r\n0,1,3\r\n",
    "byte order mark": "\ufeffx,y,value\n0,0,1\n1,0,2\n0,1,3\n",
    "quoted": '"x","y","value"\n"0","0","1"\n1,0,2\n0,1,3\n',
    "exponents": "0,0,1e0\n1.0e0,0,2.\n0,1,.3e1\n",
    "blank cells row": "0,0,1\n,,\n1,0,2\n0,1,3\n",
}


@pytest.mark.parametrize("name", list(GOOD_CSV))
def test_csv_fast_path_agrees_with_the_reference_reader(name, tmp_path):
    path = tmp_path / "m.csv"
    path.write_bytes(GOOD_CSV[name].encode("utf-8"))
    ref = _read_csv_lines(str(path))
    np.testing.assert_array_equal(ref, [[0, 0, 1], [1, 0, 2], [0, 1, 3]])
    np.testing.assert_array_equal(_read_csv_measurements(str(path)), ref)


def test_binary_formats_read_the_same(tmp_path):
    rng = np.random.default_rng(0)
    data = rng.normal(size=(1000, 3))
    np.save(tmp_path / "m.npy", data)
    np.savez(tmp_path / "m.npz", x=data[:, 0], y=data[:, 1], value=data[:, 2], notes=np.arange(3))
    np.savez(
        tmp_path / "f32.npz",
        x=data[:, 0].astype(np.float32),
        y=data[:, 1].astype(np.float32),
        value=data[:, 2].astype(np.float32),
    )
    (tmp_path / "m.csv").write_text("x,y,value\n" + "\n".join(",".join(repr(float(v)) for v in row) for row in data))
    for name in ("m.npy", "m.npz", "m.csv"):
        np.testing.assert_array_equal(read_measurements(str(tmp_path / name)), data)
    f32 = read_measurements(str(tmp_path / "f32.npz"))
    assert f32.dtype == np.float64
    np.testing.assert_array_equal(f32, data.astype(np.float32).astype(np.float64))


BAD = [
    ("m.csv", lambda p: p.write_text("x,y,value\n0,0,1\n1,1,2\n"), "at least 3 measurements"),
    ("m.csv", lambda p: p.write_text("x,y,value\n0,0,1\n1,1\n2,2,2\n"), "line 3: expected 3 columns"),
    ("m.csv", lambda p: p.write_text("x,y,value\n0,0,1\n1,1,abc\n2,2,2\n"), "line 3, field value: non-numeric"),
    ("m.csv", lambda p: p.write_text("# c\n0,0,1\n1,zz,1\n2,2,2\n"), "line 3, field y: non-numeric"),
    ("m.csv", lambda p: p.write_text("0,0,1\n1,1,nan\n2,2,2\n"), "line 2, field value: NaN or infinite"),
    ("m.csv", lambda p: p.write_text("0,0,1\n1,1,2\n2,inf,2\n"), "line 3, field y: NaN or infinite"),
    ("m.csv", lambda p: p.write_bytes(b"0,0,1\n\xff\xfe,1,2\n"), "cannot read"),
    ("m.npy", lambda p: p.write_bytes(b"not a numpy file"), "not a readable .npy"),
    ("m.npy", lambda p: np.save(p, np.zeros((5, 2))), "shape (n, 3)"),
    (
        "m.npy",
        lambda p: np.save(p, np.array([[0, 0, 1], [1, 1, 2], [2, np.nan, 3.0]])),
        "row 2 (0-based), field y: NaN or infinite",
    ),
    ("m.npz", lambda p: np.savez(p, x=np.zeros(3), y=np.zeros(3), values=np.zeros(3)), "array value: missing"),
    ("m.npz", lambda p: np.savez(p, x=np.zeros(3), y=np.zeros(4), value=np.zeros(3)), "array y: has 4 entries"),
    ("m.npz", lambda p: np.savez(p, x=np.zeros((3, 1)), y=np.zeros(3), value=np.zeros(3)), "array x: expected"),
    (
        "m.npz",
        lambda p: np.savez(p, x=np.zeros(3), y=np.zeros(3), value=np.array([0, np.inf, 1])),
        "row 1 (0-based), field value: NaN or infinite",
    ),
    ("m.npz", lambda p: p.write_bytes(b"PK garbage"), "not a readable .npz"),
]


@pytest.mark.parametrize("filename, write, problem", BAD, ids=[f"{b[0]}: {b[2]}" for b in BAD])
def test_bad_measurement_files_one_line_through_the_cli(filename, write, problem, tmp_path, capsys):
    write(tmp_path / filename)
    with pytest.raises(MapSourceError) as err:
        read_measurements(str(tmp_path / filename))
    assert err.value.key == "costmap.file" and str(tmp_path / filename) in str(err.value)
    assert problem in str(err.value), str(err.value)
    path = tmp_path / "s.toml"
    path.write_text(_toml(scenario_dict(costmap={"source": "measurements", "file": filename})))
    assert main(["scenario", "validate", str(path)]) == 2
    out = capsys.readouterr()
    assert out.err.count("\n") == 1 and problem in out.err and "Traceback" not in out.err and not out.out


@pytest.mark.parametrize(
    "costmap, key, problem",
    [
        ({"source": "measurements", "file": "m.csv", "solver": "fast"}, "costmap.solver", "expected"),
        ({"source": "gp-prior", "solver": "exact"}, "costmap.solver", "only used by source"),
        ({"source": "measurements", "file": "m.csv", "risk_kappa": -1.0}, "costmap.risk_kappa", ">= 0"),
        (
            {"source": "raster", "file": "r.npy", "interpolation": "bilinear", "risk_kappa": 1.0},
            "costmap.risk_kappa",
            "needs a GP posterior",
        ),
        ({"source": "gp-prior", "sites": "random", "n_sites": 20000}, "costmap.n_sites", "above the limit"),
    ],
)
def test_bad_solver_and_risk_keys(costmap, key, problem, tmp_path, capsys):
    (tmp_path / "m.csv").write_text("0,0,1\n1,0,2\n0,1,3\n")
    np.save(tmp_path / "r.npy", np.zeros((3, 3)))
    path = tmp_path / "s.toml"
    path.write_text(_toml(scenario_dict(costmap=costmap)))
    assert main(["scenario", "validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and key in err and problem in err


@pytest.mark.parametrize(
    "rows, problem",
    [
        ([(1e5, 1e5, 1.0), (1e5 + 1, 1e5, 2.0), (1e5, 1e5 + 1, 3.0)], "no measurement lies inside the workspace"),
        ([(0.0, 0.0, 1.0), (0.0, 0.0, 2.0), (0.0, 0.0, 3.0)], "at one point"),
        ([(0.0, 0.0, 1.0), (1.0, 0.0, 1.0), (0.0, 1.0, 1.0)], "nothing to learn hyperparameters from"),
    ],
)
def test_unusable_surveys(rows, problem, tmp_path, capsys):
    (tmp_path / "m.csv").write_text("\n".join(",".join(map(str, r)) for r in rows))
    path = tmp_path / "s.toml"
    path.write_text(_toml(scenario_dict(costmap={"source": "measurements", "file": "m.csv"})))
    assert main(["scenario", "validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "costmap.file" in err and problem in err


@pytest.mark.parametrize("suffix", [".csv", ".npy", ".npz"])
def test_measurement_count_limit_reads_only_the_size(suffix, tmp_path, capsys):
    """limits.measurements is checked before the file is read, for every format (a .npy's or .npz's
    header, a CSV's line count)."""
    rng = np.random.default_rng(0)
    data = rng.uniform(-10.0, 10.0, size=(120, 3))
    file = tmp_path / f"m{suffix}"
    if suffix == ".csv":
        np.savetxt(file, data, delimiter=",")
    elif suffix == ".npy":
        np.save(file, data)
    else:
        np.savez(file, x=data[:, 0], y=data[:, 1], value=data[:, 2])
    path = tmp_path / "s.toml"
    scenario = scenario_dict(costmap={"source": "measurements", "file": file.name})
    path.write_text(_toml(scenario | {"limits": {"measurements": 100.0}}))
    assert main(["scenario", "validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "limits.measurements" in err and "120" in err, err
    path.write_text(_toml(scenario | {"limits": {"measurements": 200.0}}))
    assert main(["scenario", "validate", str(path)]) == 0
