"""Currents from NetCDF files: analytic fields written here and read back through the
projection and the interpolation; masks; a forecast file; bad files."""

import math
import sys

import numpy as np
import pytest

xr = pytest.importorskip("xarray")

from stmcts.components import ConfigError  # noqa: E402
from stmcts.world import netcdf  # noqa: E402
from stmcts.world.forecast import ForecastCurrent  # noqa: E402
from stmcts.world.grid import Grid  # noqa: E402
from stmcts.world.netcdf import EARTH_RADIUS, FileCurrent  # noqa: E402
from stmcts.world.streams import spawn_streams  # noqa: E402

LON0, LAT0 = 10.0, 45.0
MX = EARTH_RADIUS * math.cos(math.radians(LAT0)) * math.pi / 180  # metres per degree of longitude
MY = EARTH_RADIUS * math.pi / 180


def write(path, fn, n=41, half=400.0, times=5, dt=600.0, geographic=True, units="m s-1", names=("u", "v"), nan_at=None):
    """A file of u, v = fn(t [s], x [m], y [m]) about the centre, on an n × n grid over ±half."""
    x = np.linspace(-half, half, n)
    y = np.linspace(-half, half, n)
    t = np.arange(times) * dt
    X, Y = np.meshgrid(x, y)
    U = np.stack([fn(tt, X, Y)[0] for tt in t]).astype(np.float64)
    V = np.stack([fn(tt, X, Y)[1] for tt in t]).astype(np.float64)
    if nan_at is not None:
        U[:, nan_at[0], nan_at[1]] = np.nan
        V[:, nan_at[0], nan_at[1]] = np.nan
    if geographic:
        coords = dict(lon=("lon", LON0 + x / MX, dict(units="degrees_east")), lat=("lat", LAT0 + y / MY, dict(units="degrees_north")))
        dims = ("time", "lat", "lon")
    else:
        coords = dict(x=("x", x, dict(units="m")), y=("y", y, dict(units="m")))
        dims = ("time", "y", "x")
    coords["time"] = ("time", np.datetime64("2026-01-01T00:00", "ns") + (t * 1e9).astype("timedelta64[ns]"))
    ds = xr.Dataset({names[0]: (dims, U, dict(units=units)), names[1]: (dims, V, dict(units=units))}, coords=coords)
    ds.to_netcdf(path, engine="h5netcdf")
    netcdf._CACHE.clear()
    return path


def current(path, **kw):
    kw.setdefault("centre", (LON0, LAT0))
    kw.setdefault("seconds_per_step", 60.0)
    kw.setdefault("steps", 10)
    return FileCurrent(path=str(path), **kw)


PTS = np.random.default_rng(0).uniform(-75, 75, (200, 2))


def test_uniform_and_solid_body_rotation_are_read_exactly(tmp_path):
    """Both fields are linear in x and y, so bilinear interpolation reproduces them exactly; the
    velocity becomes metres per step (60 s a step here)."""
    f = current(write(tmp_path / "u.nc", lambda t, x, y: (0.3 + 0 * x, -0.1 + 0 * y)))
    np.testing.assert_allclose(f(0, PTS), np.tile([0.3 * 60, -0.1 * 60], (200, 1)), rtol=1e-6)
    om = 1e-3
    g = current(write(tmp_path / "r.nc", lambda t, x, y: (-om * y, om * x)))
    # in field metres about the centre: the file's metres, to the projection's accuracy
    np.testing.assert_allclose(g(3, PTS), 60 * om * np.column_stack([-PTS[:, 1], PTS[:, 0]]), rtol=1e-5, atol=1e-6)


def test_x_y_files_need_no_projection_and_box_size_scales(tmp_path):
    om = 2e-3
    path = write(tmp_path / "xy.nc", lambda t, x, y: (-om * y, om * x), geographic=False, half=2000.0)
    f = current(path, centre=(0.0, 0.0), box_size=1500.0)  # the 150 m field stands for 1.5 km: 10 m a field metre
    # a field point p is 10 p real metres out, where v = ω ẑ × 10p m/s; in field metres a step: ω ẑ × p · 60
    np.testing.assert_allclose(f(0, PTS), 60 * om * np.column_stack([-PTS[:, 1], PTS[:, 0]]), rtol=1e-9, atol=1e-9)


def test_double_gyre_file_against_the_formula_and_time_is_linear(tmp_path):
    from stmcts.world.double_gyre import DoubleGyre

    g = DoubleGyre(domain=(-400.0, 400.0), peak_speed=0.3)  # as m/s on an 800 m square
    fn = lambda t, x, y: tuple(g(t / 600.0, np.column_stack([x.ravel(), y.ravel()])).T.reshape(2, *x.shape))  # noqa: E731
    f = current(write(tmp_path / "g.nc", fn, n=161, times=4), steps=20)
    for step in (0, 10):  # file times every 600 s, 60 s a step: step 10 is a file time
        expect = 60 * g(step * 60 / 600.0, PTS)
        np.testing.assert_allclose(f(step, PTS), expect, atol=2e-3 * 60 * 0.3)
    mid = 0.5 * (f(0, PTS) + f(10, PTS))
    np.testing.assert_allclose(f(5, PTS), mid, rtol=1e-12)  # linear in time between file times


def test_land_and_fill_values_are_zero_and_land(tmp_path):
    path = write(tmp_path / "m.nc", lambda t, x, y: (0.2 + 0 * x, 0 * y), nan_at=(20, 20))  # the centre node
    f = current(path)
    assert f.masked_cells == 1
    assert f(0, np.zeros((1, 2)))[0, 0] == pytest.approx(0.0)
    assert f(0, np.array([[70.0, 70.0]]))[0, 0] == pytest.approx(0.2 * 60)


def test_a_forecast_from_the_truth_file_without_error_is_the_truth(tmp_path):
    path = write(tmp_path / "r.nc", lambda t, x, y: (-1e-3 * y + 1e-5 * t, 1e-3 * x))
    truth, base = current(path), current(path)
    fc = ForecastCurrent(base, Grid(), spawn_streams(0)[0], noise_std=0.0)
    for t in (0, 4, 9):
        np.testing.assert_array_equal(fc.on_grid(t), truth(t, Grid().points()).reshape(151, 151, 2))


@pytest.mark.parametrize("make, kw, needle", [
    (None, dict(path="/nope/missing.nc"), "path='/nope/missing.nc' is not allowed: an existing NetCDF file"),
    ("garbage", {}, "cannot read"),
    ("ok", dict(u="speed"), "u='speed' is not allowed: a variable of ['u', 'v']"),
    ("ok", dict(centre=(LON0 + 1.0, LAT0)), "centre=[11.0, 45.0] is not allowed: a box of 150 m that the file's grid covers"),
    ("ok", dict(start="2026-01-01T00:30", steps=40), "mission.steps=40: 40 steps of 60 s from 2026-01-01T00:30:00 run past"),
    ("ok", dict(start="2026-01-01T01:30"), "start='2026-01-01T01:30' is not allowed: a time within the time axis"),
    ("ok", dict(start="noon"), "start='noon' is not allowed: an ISO time"),
    ("kelvin", {}, "has units 'K', not a velocity"),
    ("reversed", {}, "coordinate 'lat'"),
])
def test_bad_files_and_keys_name_the_key(tmp_path, make, kw, needle):
    path = tmp_path / "f.nc"
    if make == "garbage":
        path.write_bytes(b"not netcdf")
    elif make == "kelvin":
        write(path, lambda t, x, y: (0 * x, 0 * y), units="K")
    elif make == "reversed":
        write(path, lambda t, x, y: (0 * x, 0 * y))
        ds = xr.open_dataset(path).load()
        ds.close()
        ds.isel(lat=slice(None, None, -1)).to_netcdf(tmp_path / "g.nc", engine="h5netcdf")
        path = tmp_path / "g.nc"
    elif make == "ok":
        write(path, lambda t, x, y: (0 * x, 0 * y))
    netcdf._CACHE.clear()
    with pytest.raises(ConfigError) as e:
        current(kw.pop("path", path), **kw)
    assert needle in str(e.value)


def test_a_netcdf4_file_without_the_data_extra_says_how_to_install_it(tmp_path, monkeypatch):
    path = write(tmp_path / "u.nc", lambda t, x, y: (0 * x, 0 * y))  # NetCDF-4 (HDF5)
    monkeypatch.setitem(sys.modules, "h5netcdf", None)
    monkeypatch.setitem(sys.modules, "netCDF4", None)
    with pytest.raises(ConfigError, match=r"pip install 'stmcts\[data\]'"):
        current(path)


@pytest.mark.slow  # a mission per planner
def test_every_planner_runs_on_the_shipped_example():
    from helpers import compose
    from stmcts.config import OPTIONS
    from stmcts.io import tables
    from stmcts.mission import run_mission

    for planner in sorted(OPTIONS["planner"]):
        cfg = compose(["scenario=netcdf_example", f"planner={planner}", "mission.steps=3", "mission.actions_per_step=2"]
                      + ([] if planner in ("greedy", "lawnmower") else ["planner.iterations=5"]))
        t = tables(run_mission(cfg))["metrics"]
        assert np.isfinite(t["rmse"]).all(), planner


def test_a_bad_file_through_the_cli_is_one_line_exit_2(cli, tmp_path):
    r = cli(["run", "scenario=netcdf_example", "env.current.path=/nope.nc"])
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "env.current.path='/nope.nc' is not allowed" in lines[0], r.stderr
    assert not (tmp_path / "outputs").exists()


def test_a_file_rewritten_under_its_name_is_read_again(tmp_path):
    """The reader keeps a file's data for the next job of a sweep; a file rewritten since (the
    run's identity then records the new content) must give the new velocities, not the old."""
    import os

    old = write(tmp_path / "a.nc", lambda t, x, y: (0.3 + 0 * x, -0.1 + 0 * y))
    new = write(tmp_path / "b.nc", lambda t, x, y: (0.2 + 0 * x, 0.1 + 0 * y))
    path = tmp_path / "current.nc"
    os.replace(old, path)
    np.testing.assert_allclose(current(path)(0, PTS[:1]), [[0.3 * 60, -0.1 * 60]], rtol=1e-6)
    os.replace(new, path)  # netcdf._CACHE is not cleared here: a second job in the same process
    np.testing.assert_allclose(current(path)(0, PTS[:1]), [[0.2 * 60, 0.1 * 60]], rtol=1e-6)
