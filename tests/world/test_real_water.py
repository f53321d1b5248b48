"""Real water: currents from a file a day with the units the files leave out, land from their
missing nodes, the persistence forecast (never later than its latency), spills that start over
water and stop at the coast, and the shipped GlobCurrent crop (scenario=agulhas)."""

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.io import netcdf_file

from helpers import TINY, compose, one_line, run_cli

xr = pytest.importorskip("xarray")

from stmcts.components import ConfigError  # noqa: E402
from stmcts.world import netcdf  # noqa: E402
from stmcts.world.grid import Grid  # noqa: E402
from stmcts.world.land import Land, held_ashore, scatter  # noqa: E402
from stmcts.world.netcdf import FileCurrent  # noqa: E402
from stmcts.world.persistence import PersistenceForecast  # noqa: E402

N, HALF = 11, 1000.0  # an 11 × 11 x/y grid over ±1 km, 200 m apart
AXIS = np.linspace(-HALF, HALF, N)
DAY = 86400.0


def daily(folder: Path, U, V, days: int = 4, cf: bool = False, first: int = 0) -> list[Path]:
    """One netCDF-3 file a day, as GlobCurrent writes them: u, v (1, N, N) per file with the units
    in a non-CF 'Unit' attribute (or CF 'units' with cf=True), time as days since 2002-01-01.
    U, V: functions of the day index -> (N, N) [m/s]."""
    folder.mkdir(parents=True, exist_ok=True)
    unit = "units" if cf else "Unit"
    paths = []
    for d in range(first, first + days):
        p = folder / f"2002{1 + d // 28:02d}{1 + d % 28:02d}-current.nc"
        with netcdf_file(p, "w") as f:
            f.createDimension("time", None)
            f.createDimension("y", N)
            f.createDimension("x", N)
            t = f.createVariable("time", "f8", ("time",))
            t[:] = [float(d)]
            setattr(t, unit, "days since 2002-01-01")
            for name, vals in (("x", AXIS), ("y", AXIS)):
                a = f.createVariable(name, "f8", (name,))
                a[:] = vals
                a.units = "m"
            for name, fn in (("east", U), ("north", V)):
                v = f.createVariable(name, "f8", ("time", "y", "x"))
                v[:] = np.asarray(fn(d), dtype=float).reshape(1, N, N)
                setattr(v, unit, "m s-1")
        paths.append(p)
    netcdf._CACHE.clear()
    return paths


def current(path, **kw):
    kw = dict(dict(u="east", v="north", units="m s-1", time_units="days since 2002-01-01", centre=(0.0, 0.0),
                   box_size=1500.0, seconds_per_step=3600.0, steps=10), **kw)
    return FileCurrent(path=path, **kw)


def uniform(value):
    return lambda d: np.full((N, N), value(d) if callable(value) else value)


PTS = np.random.default_rng(0).uniform(-75, 75, (50, 2))


# ---------------------------------------------------------------------------------------------
# files: a glob or a list, units from the config
# ---------------------------------------------------------------------------------------------


def test_a_glob_and_a_list_read_the_days_in_time_order(tmp_path):
    """Day d holds u = 0.1 d m/s: the truth at hour h is linear between the days, 10 field m a
    step per m/s (3600 s a step, 10 real m a field m)."""
    paths = daily(tmp_path / "d", uniform(lambda d: 0.1 * d), uniform(0.0))
    by_glob = current(str(tmp_path / "d" / "*.nc"), steps=72)
    by_list = current([str(p) for p in reversed(paths)], steps=72)  # any order: sorted by time
    for t in (0, 12, 24, 36, 71):
        expect = 0.1 * (t / 24.0) * 360.0
        np.testing.assert_allclose(by_glob(t, PTS)[:, 0], expect, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(by_glob(t, PTS), by_list(t, PTS))


def test_units_the_files_leave_out_come_from_the_config(tmp_path):
    daily(tmp_path / "d", uniform(0.2), uniform(0.0))
    glob = str(tmp_path / "d" / "*.nc")
    with pytest.raises(ConfigError, match=r"units=None is not allowed: the unit of 'east'.*'Unit': 'm s-1'"):
        current(glob, units=None)
    with pytest.raises(ConfigError, match=r"time_units: .*not dates.*'Unit': 'days since 2002-01-01'"):
        current(glob, time_units=None)
    with pytest.raises(ConfigError, match=r"units='furlongs' is not allowed: a velocity unit"):
        current(glob, units="furlongs")
    np.testing.assert_allclose(current(glob, units="cm s-1")(0, PTS)[:, 0], 0.2 * 0.01 * 360.0)
    # a file that gives CF units keeps its own: the config's are for files that do not
    daily(tmp_path / "cf", uniform(0.2), uniform(0.0), cf=True)
    np.testing.assert_allclose(current(str(tmp_path / "cf" / "*.nc"), units="cm s-1", time_units=None)(0, PTS)[:, 0],
                               0.2 * 360.0)


@pytest.mark.parametrize("spoil, needle", [
    ("grid", "its 'x' axis differs from that of"),
    ("names", "its variables ['east', 'up'] are not those of"),
    ("none", "a glob that matches files"),
    ("twice", "20020102-current.nc hold the same time, 2002-01-02T00:00:00"),
])
def test_files_that_do_not_fit_together_are_named(tmp_path, spoil, needle):
    paths = daily(tmp_path / "d", uniform(0.2), uniform(0.0), days=3)
    glob = str(tmp_path / "d" / "*.nc")
    if spoil == "grid":
        with netcdf_file(paths[1], "a") as f:
            f.variables["x"][:] = AXIS * 1.01
    elif spoil == "names":
        ds = xr.open_dataset(paths[2], decode_times=False).load()
        ds.close()
        ds.rename({"north": "up"}).to_netcdf(paths[2], format="NETCDF3_CLASSIC", engine="scipy")
    elif spoil == "none":
        glob = str(tmp_path / "d" / "*.nope")
    elif spoil == "twice":
        daily(tmp_path / "d2", uniform(0.2), uniform(0.0), days=1, first=1)
        glob = [glob, str(tmp_path / "d2" / "*.nc")]
    netcdf._CACHE.clear()
    with pytest.raises(ConfigError, match="path") as e:
        current(glob)
    assert needle in str(e.value)


def test_each_file_is_read_by_its_own_time_units(tmp_path):
    """Day d's file says its time as 0 days since 2002-01-(d+1) or as 24 d hours since
    2002-01-01: either way the days are a day apart."""
    paths = daily(tmp_path / "d", uniform(lambda d: 0.01 * (d + 1)), uniform(0.0), days=3, cf=True)
    for k, p in enumerate(paths):
        with netcdf_file(p, "a") as f:
            t = f.variables["time"]
            if k == 1:
                t[:] = [0.0]
                t.units = "days since 2002-01-02"
            if k == 2:
                t[:] = [48.0]
                t.units = "hours since 2002-01-01"
    netcdf._CACHE.clear()
    f = current(str(tmp_path / "d" / "*.nc"), time_units=None, steps=48)
    for t in (0, 24, 36, 48):
        np.testing.assert_allclose(f(t, PTS)[:, 0], 0.01 * (1 + t / 24.0) * 360.0, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# land
# ---------------------------------------------------------------------------------------------


def test_land_is_where_the_interpolated_water_nodes_fall_below_a_half(tmp_path):
    """NaN on the file's nodes x >= 600 m (field x >= 60): water interpolates linearly from 1 at
    x = 400 (field 40) to 0 at 600 (field 60), so the coast is at field x = 50."""
    land_cols = AXIS >= 600.0
    u = lambda d: np.where(land_cols[None, :], np.nan, 0.1 + 0 * AXIS[:, None])  # noqa: E731
    daily(tmp_path / "d", u, uniform(0.0))
    f = current(str(tmp_path / "d" / "*.nc"))
    land = f.land(Grid())
    x = Grid().axis
    np.testing.assert_array_equal(land.cells, np.broadcast_to(x[None, :] > 50.0, (151, 151)))
    assert land.hits(np.array([[50.4, 0.0], [50.6, 0.0]])).tolist() == [False, True]
    np.testing.assert_allclose(land.clearance[75, 0], 126.0)  # from x = -75 to the first land cell, x = 51
    daily(tmp_path / "w", uniform(0.1), uniform(0.0))
    assert current(str(tmp_path / "w" / "*.nc")).land(Grid()) is None  # no NaN: no land


def test_the_spill_starts_over_water_in_its_disc_and_stops_at_the_coast():
    grid = Grid()
    cells = np.broadcast_to(grid.axis[None, :] > 20.0, grid.shape)
    land = Land(grid, cells)
    starts = np.array([scatter(np.array([[10.0, 0.0]]), 30.0, (-75, 75), land, np.random.default_rng(s))[0]
                       for s in range(300)])
    assert np.all(np.hypot(starts[:, 0] - 10, starts[:, 1]) <= 30.0) and not land.hits(starts).any()
    assert starts[:, 0].max() > 19.0 and starts[:, 0].min() < -19.0  # spread over the disc's water
    with pytest.raises(ValueError, match="holds no water"):
        scatter(np.array([[60.0, 0.0]]), 10.0, (-75, 75), land, np.random.default_rng(0))
    with pytest.raises(ValueError, match="is on land"):
        scatter(np.array([[60.0, 0.0]]), 0.0, (-75, 75), land, np.random.default_rng(0))
    before = np.array([[19.0, 0.0], [0.0, 0.0]])
    after = before + [[3.0, 1.0], [3.0, 1.0]]
    np.testing.assert_array_equal(held_ashore(before, after, land), [[19.0, 0.0], [3.0, 1.0]])


# ---------------------------------------------------------------------------------------------
# the persistence forecast
# ---------------------------------------------------------------------------------------------


def test_persistence_holds_the_analysis_a_latency_old_and_never_a_later_one(tmp_path):
    """Day d holds u = 0.01 (d + 1) m/s. With a day's latency, the forecast of hour h of a mission
    from day 1 holds day floor(h / 24)'s analysis; spoiling every analysis after the instant
    step t's forecast may read (t·dt − latency) leaves that forecast unchanged."""
    u = uniform(lambda d: 0.01 * (d + 1))
    daily(tmp_path / "d", u, uniform(0.0), days=5)
    truth = current(str(tmp_path / "d" / "*.nc"), start="2002-01-02T00:00", steps=60)
    fc = PersistenceForecast(truth, DAY)
    for t in (0, 1, 23, 24, 47, 48, 60):
        np.testing.assert_allclose(fc(t, PTS)[:, 0], 0.01 * (t // 24 + 1) * 360.0, rtol=1e-12)
        assert fc.analysis_time(t) == np.datetime64("2002-01-01") + np.timedelta64(t // 24, "D")
    t = 30  # reads the analysis of day 1 (hour 30 of day 2's mission is day 2, 06:00, less a day)
    spoiled = lambda d: np.full((N, N), 0.01 * (d + 1) if d <= 1 else 0.3)  # noqa: E731 - days 2.. replaced
    daily(tmp_path / "s", spoiled, uniform(0.0), days=5)
    fs = PersistenceForecast(current(str(tmp_path / "s" / "*.nc"), start="2002-01-02T00:00", steps=60), DAY)
    np.testing.assert_array_equal(fs(t, PTS), fc(t, PTS))
    assert not np.array_equal(fs(48, PTS), fc(48, PTS))  # and it did read the files
    with pytest.raises(ConfigError, match=r"forecast.latency=172800.0 is not allowed: a latency the files cover"):
        PersistenceForecast(truth, 2 * DAY)  # the files begin a day before the start


def test_persistence_refuses_a_look_ahead_past_its_latency_and_a_truth_not_from_files(tmp_path):
    daily(tmp_path / "d", uniform(0.01), uniform(0.0), days=3)
    base = ["env/current=file", f"env.current.path={tmp_path / 'd'}/*.nc", "env.current.u=east", "env.current.v=north",
            "env.current.units=m s-1", "env.current.time_units=days since 2002-01-01", "env.current.centre=[0,0]",
            "env.current.box_size=1500", "env.current.seconds_per_step=3600", "env.current.start=2002-01-02T00:00",
            "forecast.kind=persistence", "forecast.noise_std=0", "planner=mpts", "mission.steps=3", "hydra.run.dir=out"]
    r = run_cli(["run", *base, "forecast.latency=3000"], tmp_path)
    assert "forecast.latency=3000.0 is not allowed: at least the look-ahead's 4 steps of 3600 s" in one_line(r)
    r = run_cli(["run", "forecast.kind=persistence", *TINY, "hydra.run.dir=out"], tmp_path)
    assert "forecast.kind='persistence' is not allowed: truth, or file" in one_line(r)
    assert not (tmp_path / "out").exists()
    r = run_cli(["run", *base, "env.start_scatter=5"], tmp_path)
    assert r.returncode == 0, r.stderr


# ---------------------------------------------------------------------------------------------
# the shipped crop and scenario=agulhas
# ---------------------------------------------------------------------------------------------

DATA = Path(__file__).resolve().parents[2] / "stmcts" / "data" / "agulhas"


def test_the_shipped_crop_is_small_credited_and_as_the_originals_are():
    files = sorted(DATA.glob("*.nc"))
    assert len(files) == 92 and sum(f.stat().st_size for f in files) <= 2_000_000
    assert "Rio, S. Mulet and N. Picot" in (DATA / "SOURCE.md").read_text()
    ds = xr.open_dataset(files[0], decode_times=False)
    assert ds["eastward_eulerian_current_velocity"].attrs == {"Unit": "m s-1"}  # not CF: as the originals
    assert ds["time"].attrs == {"Unit": "days since 1900-1-1"} and np.isnan(ds["eastward_eulerian_current_velocity"]).any()
    ds.close()


def test_agulhas_runs_offline_with_land_a_real_forecast_and_spills_over_water(tmp_path):
    from stmcts.io import tables
    from stmcts.mission import run_mission

    log = run_mission(compose(["scenario=agulhas", "planner=greedy", "mission.steps=8", "seed=4"]))
    m = log.metrics
    land = Land(log.grid, log.land)
    assert land.any
    centres = np.array([[r["hotspot_x"], r["hotspot_y"]] for r in m])
    assert not land.hits(centres).any()
    assert np.hypot(*(centres[0] - [10.0, -10.0])) <= 20.0  # its disc
    assert all(r["forecast_error"] > 0 for r in m)  # a real forecast: not the truth
    snaps = tables(log)["snapshots"]
    assert len(snaps) and all(np.array_equal(g["land"].to_numpy(), log.land.ravel()) for _, g in snaps.groupby("step"))
    other = run_mission(compose(["scenario=agulhas", "planner=greedy", "mission.steps=1", "seed=5"]))
    assert other.metrics[0]["hotspot_x"] != m[0]["hotspot_x"]  # a start per seed


ASHORE = "env.field.hotspots=[{mean:[-60.0,60.0],variance:50.0}]"


@pytest.mark.parametrize("more, needle", [
    (["env.start_scatter=5", ASHORE], "env.start_scatter: the disc of 5 m about hotspot 0's start (-60, 60) holds no water"),
    (["env.start_scatter=0", ASHORE], "env.field: hotspot 0's start (-60, 60) is on land"),
    (["env.current.units=knots"], "env.current.units='knots' is not allowed: a velocity unit"),
    (["forecast.correction=bias", "forecast.correction_std=null"],
     "forecast.correction_std=None is not allowed: the std of the error the correction estimates"),
    (["env.current.path=pkg:agulhas/*.grib"], "env.current.path='pkg:agulhas/*.grib' is not allowed: a glob that matches files"),
])
def test_agulhas_with_no_start_over_water_or_a_bad_key_is_one_line(tmp_path, more, needle):
    r = run_cli(["run", "scenario=agulhas", "mission.steps=2", "hydra.run.dir=out", *more], tmp_path)
    assert needle in one_line(r)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow  # a run, its figures and a GIF
def test_the_figures_and_the_gif_draw_the_coast(tmp_path):
    from stmcts.report.animate import _land

    r = run_cli(["run", "scenario=agulhas", "planner=greedy", "mission.steps=3", "output.snapshot_steps=[1,2]",
                 "hydra.run.dir=out"], tmp_path)
    assert r.returncode == 0, r.stderr
    land = _land(tmp_path / "out")
    assert land is not None and 0.2 < land.mean() < 0.4  # the north-west's coast: 29% of the cells
    r = run_cli(["plot", "out", "--out", "figs", "--animate", "out"], tmp_path)
    assert r.returncode == 0, r.stderr
    from PIL import Image

    with Image.open(tmp_path / "figs" / "snapshots.png") as im:  # the land's grey is drawn
        rgb = np.asarray(im.convert("RGB")).reshape(-1, 3)
    assert np.mean(np.all(np.abs(rgb.astype(int) - 179) <= 3, axis=1)) > 0.02
    assert (tmp_path / "figs" / "out.gif").stat().st_size > 0


def test_agulhas_needs_no_hdf5_reader(monkeypatch):
    """The shipped files are NetCDF-3: the core install (xarray, scipy) reads them."""
    from stmcts.mission import run_mission

    for name in ("h5netcdf", "h5py", "netCDF4"):
        monkeypatch.setitem(sys.modules, name, None)
    netcdf._CACHE.clear()
    log = run_mission(compose(["scenario=agulhas", "planner=greedy", "mission.steps=1"]))
    assert np.isfinite(log.metrics[0]["rmse"])
