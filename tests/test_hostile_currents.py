"""Hostile current files: the contract is that a run reads them correctly or stops with one line
naming the file and the check, exit 2, nothing written. Each file is written here, small; then
Hypothesis over attributes, fill values, units and keys, against an independent oracle."""

import itertools
import json
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from helpers import TINY, one_line, run_cli

xr = pytest.importorskip("xarray")

from stmcts.components import ConfigError  # noqa: E402
from stmcts.world import netcdf  # noqa: E402
from stmcts.world.netcdf import FileCurrent  # noqa: E402

N, HALF = 11, 1000.0  # an 11 x 11 x/y grid over ±1 km, 200 m apart
AXIS = np.linspace(-HALF, HALF, N)
T0 = np.datetime64("2026-01-01T00:00", "ns")


def write(path, U=0.2, V=-0.1, times=6, dt=600.0, units="m s-1", fill=None, time_units=None, depth=0, names=("u", "v"),
          start=T0):
    """u, v on the x/y grid AXIS² at `times` instants `dt` [s] apart; U, V scalars or (times, N, N)
    arrays; `fill` declared as the _FillValue; `time_units` writes the time axis as numbers in
    those units instead of dates; `depth` levels, level L holding (L + 1) · U (a declared fill
    stays the fill)."""
    shape = (times, N, N)
    U, V = np.broadcast_to(np.asarray(U, float), shape), np.broadcast_to(np.asarray(V, float), shape)
    dims = ("time", "y", "x")
    if depth:
        level = np.arange(1, depth + 1, dtype=float)[None, :, None, None]
        declared = fill is not None and not np.isnan(fill)
        U, V = ((np.where(F[:, None] == fill, fill, F[:, None] * level) if declared else F[:, None] * level)
                for F in (U, V))  # a declared fill stays the fill at every level
        dims = ("time", "depth", "y", "x")
    coords = dict(x=("x", AXIS, dict(units="m")), y=("y", AXIS, dict(units="m")))
    if depth:
        coords["depth"] = ("depth", 5.0 * np.arange(depth), dict(units="m", positive="down"))
    t = np.arange(times) * dt
    if time_units is None:
        coords["time"] = ("time", start + (t * 1e9).astype("timedelta64[ns]"))
    else:
        per = {"hours": 3600.0, "days": 86400.0}.get(time_units.split()[0], 1.0)
        coords["time"] = ("time", t / per, dict(units=time_units))
    ds = xr.Dataset({names[0]: (dims, U, dict(units=units)), names[1]: (dims, V, dict(units=units))}, coords=coords)
    ds.to_netcdf(path, engine="h5netcdf", encoding={n: {"_FillValue": fill} for n in names})
    netcdf._CACHE.clear()
    return path


def args_for(path, *more):
    return ["env/current=file", f"env.current.path={path}", "env.current.centre=[0,0]", "env.current.seconds_per_step=60",
            *TINY, "hydra.run.dir=out", *more]


def refused(tmp_path, path, *more, truth=None):
    """The run of `path` (as the truth, or as the forecast of `truth`) is one line naming the
    file, exit 2, and writes nothing."""
    r = run_cli(["run", *args_for(truth or path, *more)], tmp_path)
    line = one_line(r)
    assert str(path) in line, line
    assert not (tmp_path / "out").exists() and not (tmp_path / "outputs").exists()
    return line


def blocks(value, rows):
    """(6, N, N) of 0.2 with the top `rows` rows set to `value`."""
    a = np.full((6, N, N), 0.2)
    a[:, N - rows:, :] = value
    return a


# ---------------------------------------------------------------------------------------------
# 3. Currents that are physically absurd
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("make, more, needle", [
    (dict(U=1e30), [], "speeds up to 1e+30 m/s"),  # no _FillValue
    (dict(U=blocks(-9999.0, 4), V=blocks(-9999.0, 4)), [], "a fill value without a _FillValue attribute"),
    (dict(U=np.nan, V=np.nan), [], "only 0 of the"),  # all NaN
    (dict(U=-9999.0, V=-9999.0, fill=-9999.0), [], "only 0 of the"),  # all fill, declared
    (dict(U=blocks(np.nan, 7), V=blocks(np.nan, 7)), [], "at least 50% must"),  # mostly missing
    (dict(), ["env.current.v=u"], "env.current.v='u' is not allowed: another variable than u's"),
    (dict(time_units="hours"), [], "the time axis 'time' is not dates"),
    (dict(time_units="seconds"), [], "units 'seconds'"),
    (dict(time_units="hours since noon-ish"), [], "cannot decode its times (unable to decode time units"),
    (dict(depth=3), ["env.current.depth_index=-1"], "depth_index=-1 is not allowed: a level of the 'depth' axis"),
    (dict(depth=3), ["env.current.depth_index=99"], "depth_index=99 is not allowed: a level of the 'depth' axis"),
    (dict(), ["env.current.depth_index=1"], "has no depth axis"),
    (dict(), ["env.current.box_size=1.0"], "env.current.box_size: "),  # 0.22 m/s is 2,000 field m a step
    (dict(), ["env.current.box_size=1e7"], "env.current.box_size=10000000.0 is not allowed: a box of at most"),
    (dict(), ["env.current.seconds_per_step=1600"], "mission.steps=2: 2 steps of 1600 s"),
    (dict(units="cm s-1", U=1500.0), [], "speeds up to 15 m/s"),
])
def test_an_absurd_current_file_is_one_line_naming_the_file(tmp_path, make, more, needle):
    path = write(tmp_path / "c.nc", **make)
    line = refused(tmp_path, path, *more)
    assert needle in line, line


def test_a_box_size_of_1e_300_is_refused_before_the_file_is_read(tmp_path):
    """The hotspot once ended 1e304 m away."""
    r = run_cli(["run", *args_for(write(tmp_path / "c.nc"), "env.current.box_size=1e-300")], tmp_path)
    assert "env.current.box_size=1e-300 is not allowed: null or a width of water in [1, 2e+07] m" in one_line(r)
    assert not (tmp_path / "out").exists()


def test_mission_steps_past_the_files_times_name_mission_steps_and_the_range(tmp_path):
    line = refused(tmp_path, write(tmp_path / "c.nc"), "mission.steps=60")  # 60 steps of 60 s; the file has 50 min
    assert "mission.steps=60" in line and "2026-01-01T00:00:00 to 2026-01-01T00:50:00" in line and "at most 50" in line
    assert "start" not in line.split("mission.steps")[0], line


def _forecast(path):
    return ["forecast.kind=file", "+forecast.file._target_=stmcts.world.netcdf.FileCurrent", f"+forecast.file.path={path}",
            "+forecast.file.centre=[0,0]", "+forecast.file.seconds_per_step=60", "+forecast.file.steps=2"]


def test_a_forecast_file_without_data_for_the_missions_times_is_refused(tmp_path):
    truth = write(tmp_path / "truth.nc")
    later = write(tmp_path / "later.nc", start=T0 + np.timedelta64(2, "h"))  # another day's forecast, with start=null
    r = run_cli(["run", *args_for(truth, *_forecast(later))], tmp_path)
    assert "forecast.file.start=None is not allowed: the truth's step 0, 2026-01-01T00:00:00, not 2026-01-01T02:00:00" in one_line(r)
    empty = np.full((6, N, N), 0.1)
    empty[:2] = np.nan  # data only after the mission's first 20 minutes
    line = refused(tmp_path, write(tmp_path / "empty.nc", U=empty, V=empty), *_forecast(tmp_path / "empty.nc"), truth=truth)
    assert line.startswith(f"stmcts: error: forecast.file.path: {tmp_path / 'empty.nc'}: only 0 of the"), line
    assert "at 2026-01-01T00:00:00" in line


def test_the_same_file_as_truth_and_forecast_runs(tmp_path):
    """The checks refuse what is wrong, not a forecast file that is right."""
    truth = write(tmp_path / "truth.nc")
    r = run_cli(["run", *args_for(truth, *_forecast(truth))], tmp_path)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "out" / "manifest.json").read_text())["status"] == "completed"


# ---------------------------------------------------------------------------------------------
# 4. Staggered (C-grid) files are read
# ---------------------------------------------------------------------------------------------


def _u(x, y):
    return 0.2 + 0.1 * np.sin(y / 600.0) + 1e-4 * x  # linear along x, where a C grid staggers u


def _v(x, y):
    return -0.1 + 0.1 * np.cos(x / 500.0) + 1e-4 * y  # linear along y


def write_staggered(path, collocated):
    """The same water on the cells' centres (collocated) or on a C grid: u on the cells' west
    and east faces (x ± 100 m), v on their south and north faces (y ± 100 m)."""
    xu = AXIS if collocated else np.concatenate([AXIS - 100.0, [AXIS[-1] + 100.0]])
    yv = AXIS if collocated else np.concatenate([AXIS - 100.0, [AXIS[-1] + 100.0]])
    times = T0 + (np.arange(4) * 600e9).astype("timedelta64[ns]")
    Xu, Yu = np.meshgrid(xu, AXIS)
    Xv, Yv = np.meshgrid(AXIS, yv)
    uc = ("time", "y", "x" if collocated else "x_u")
    vc = ("time", "y" if collocated else "y_v", "x")
    coords = dict(time=("time", times), x=("x", AXIS, dict(units="m")), y=("y", AXIS, dict(units="m")))
    if not collocated:
        coords["x_u"] = ("x_u", xu, dict(units="m", axis="X"))
        coords["y_v"] = ("y_v", yv, dict(units="m", axis="Y"))
    ds = xr.Dataset({"u": (uc, np.stack([_u(Xu, Yu)] * 4), dict(units="m s-1")),
                     "v": (vc, np.stack([_v(Xv, Yv)] * 4), dict(units="m s-1"))}, coords=coords)
    ds.to_netcdf(path, engine="h5netcdf")
    netcdf._CACHE.clear()
    return path


def test_a_staggered_file_gives_the_collocated_files_velocities(tmp_path):
    kw = dict(centre=(0.0, 0.0), box_size=1500.0, seconds_per_step=60.0, steps=10)
    a = FileCurrent(path=str(write_staggered(tmp_path / "c.nc", collocated=True)), **kw)
    b = FileCurrent(path=str(write_staggered(tmp_path / "s.nc", collocated=False)), **kw)
    pts = np.random.default_rng(1).uniform(-75, 75, (300, 2))
    np.testing.assert_allclose(b(3, pts), a(3, pts), rtol=1e-12, atol=1e-12)
    # and both are the water's, to the bilinear error (h² |f''| / 8 < 2e-3 m/s): 10 real metres
    # a field metre, 60 s a step, so 6 field m a step per m/s
    x, y = 10.0 * pts.T
    np.testing.assert_allclose(a(0, pts), 6.0 * np.column_stack([_u(x, y), _v(x, y)]), atol=6.0 * 2e-3)


def test_a_staggered_file_runs_through_the_cli(tmp_path):
    path = write_staggered(tmp_path / "s.nc", collocated=False)
    r = run_cli(["run", *args_for(path, "env.current.box_size=1500")], tmp_path)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert json.loads((tmp_path / "out" / "manifest.json").read_text())["status"] == "completed"


# ---------------------------------------------------------------------------------------------
# 8. A relative path, in every job of a joblib sweep
# ---------------------------------------------------------------------------------------------


@pytest.mark.slow  # a launcher: a process per job
def test_a_relative_path_is_the_same_file_in_every_joblib_job(tmp_path):
    (tmp_path / "data").mkdir()
    write(tmp_path / "data" / "c.nc")
    common = ["env/current=file", "env.current.centre=[0,0]", "env.current.seconds_per_step=60", *TINY]
    r = run_cli(["run", "-m", *common, "env.current.path=data/c.nc", "seed=0,1", "hydra/launcher=joblib",
                 "hydra.job.chdir=true", "hydra.sweep.dir=sw"], tmp_path)
    assert r.returncode == 0, r.stderr
    r = run_cli(["run", *common, f"env.current.path={tmp_path / 'data' / 'c.nc'}", "seed=1", "hydra.run.dir=single"], tmp_path)
    assert r.returncode == 0, r.stderr
    for job in ("0_mpts_seed0", "1_mpts_seed1"):
        assert json.loads((tmp_path / "sw" / job / "manifest.json").read_text())["status"] == "completed"
    a = pd.read_parquet(tmp_path / "sw" / "1_mpts_seed1" / "samples.parquet")
    b = pd.read_parquet(tmp_path / "single" / "samples.parquet")
    pd.testing.assert_frame_equal(a, b, check_exact=True)


def test_a_relative_path_that_does_not_exist_says_where_it_looked(tmp_path):
    r = run_cli(["run", *args_for("data/none.nc")], tmp_path)
    assert "is not allowed: an existing NetCDF file" in one_line(r) and str(tmp_path / "data" / "none.nc") in r.stderr
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------
# Hypothesis: random attributes, fill values, units and keys against an oracle
# ---------------------------------------------------------------------------------------------

FACTOR = {"m s-1": 1.0, "cm/s": 0.01, "K": None, "": None, "knots": None}
DATED = {None: True, "hours since 2026-01-01": True, "days since 2026-01-01T00:00": True, "hours": False, "seconds": False,
         "hours since then": False}
_NAMES = itertools.count()  # a file name per example: xarray may hold a refused file open
#: Each key's usable values, then values that may not be (the oracle decides): a file has the
#: first and up to two keys of the second.
USABLE = dict(u0=[0.3, -1.2, 7.0], units=["m s-1", "cm/s"], fill=[np.nan], declared=[True, False], rows=[0, 3],
              time_units=[None, "hours since 2026-01-01", "days since 2026-01-01T00:00"], depth=[0, 3], depth_index=[0],
              box_size=[1800.0, 1500.0], seconds=[60.0], same=[False])
OTHERS = dict(u0=[12.0, 40.0, 300.0], units=["K", "", "knots"], fill=[-9999.0, 1e30, 2.0], rows=[6, 11],
              time_units=["hours", "seconds", "hours since then"], depth_index=[-1, 2, 99],
              box_size=[1e-300, 0.5, 2500.0, 3e7], seconds=[5000.0], same=[True])


@st.composite
def hostile_files(draw):
    case = {k: draw(st.sampled_from(v)) for k, v in USABLE.items()}
    for k in draw(st.lists(st.sampled_from(sorted(OTHERS)), max_size=2, unique=True)):
        case[k] = draw(st.sampled_from(OTHERS[k]))
    return case


def oracle(c) -> tuple[bool, list[float]]:
    """Whether the file of case `c` is usable, and (if so) the velocity [m/s] below its top rows."""
    factor, rows = FACTOR[c["units"]], c["rows"]
    level = c["depth_index"] + 1
    missing = math.isnan(c["fill"]) or c["declared"]
    speeds = []
    if rows < N:
        speeds.append(abs(c["u0"]) * level * (factor or 0))
    if rows and not missing:
        speeds.append(math.hypot(c["fill"], c["fill"]) * level * (factor or 0))
    top = max(speeds, default=0.0)
    usable = (factor is not None and DATED[c["time_units"]] and not c["same"]
              and (0 <= c["depth_index"] < c["depth"] or c["depth_index"] == 0 == c["depth"])
              and 1.0 <= c["box_size"] <= 2 * HALF  # the grid spans 2 km
              and (not missing or N - rows >= N / 2) and top <= 10.0
              and top * c["seconds"] / (c["box_size"] / 150.0) <= 150.0)
    below = [c["u0"], 0.0] if rows < N else [c["fill"], c["fill"]]
    return usable, [w * level * (factor or 0) for w in below]


@pytest.mark.slow  # a long property search
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(c=hostile_files())
def test_a_random_file_is_read_right_or_refused_in_one_line(tmp_path, c):
    """A uniform u0 (times the level's number) below the top `rows` rows, `fill` in them: the
    oracle knows from how the file was made whether it is usable and what it holds."""
    U = np.full((6, N, N), c["u0"])
    V = np.zeros((6, N, N))
    for F in (U, V):
        F[:, N - c["rows"]:, :] = c["fill"]
    declared = c["declared"] and not math.isnan(c["fill"])
    path = write(tmp_path / f"h{next(_NAMES)}.nc", U=U, V=V, dt=3600.0, units=c["units"], fill=c["fill"] if declared else None,
                 time_units=c["time_units"], depth=c["depth"])
    usable, velocity = oracle(c)
    event("usable" if usable else "refused")
    kw = dict(path=str(path), centre=(0.0, 0.0), box_size=c["box_size"], seconds_per_step=c["seconds"], steps=2,
              depth_index=c["depth_index"], v="u" if c["same"] else "v")
    if not usable:
        with pytest.raises(ConfigError) as e:
            FileCurrent(**kw)
        assert "\n" not in str(e.value)
        return
    f = FileCurrent(**kw)
    scale = c["box_size"] / 150.0  # real metres a field metre; this box spans the whole grid
    y_top = AXIS[N - c["rows"] - 2] / scale if 0 < c["rows"] < N else HALF  # cells below the top rows
    pts = np.column_stack([np.linspace(-70, 70, 9), np.linspace(-70, min(y_top, 70), 9)])
    want = np.tile(np.asarray(velocity) * c["seconds"] / scale, (9, 1))
    for t in (0, 1):
        np.testing.assert_allclose(f(t, pts), want, rtol=1e-12, atol=1e-12)


def test_a_grid_of_dimensions_without_coordinate_values_is_refused(tmp_path):
    """A ROMS-like C grid: u on (time, eta_u, xi_u), v on (time, eta_v, xi_v), no coordinate
    variables. Its indices are not positions (and u and v sit half a cell apart): one line."""
    t = np.datetime64("2026-01-01T00:00", "ns") + (np.arange(5) * 600 * 10**9).astype("timedelta64[ns]")
    u = np.full((5, 10, 11), 0.1)
    v = np.full((5, 11, 10), 0.1)
    ds = xr.Dataset({"u": (("time", "eta_u", "xi_u"), u, {"units": "m s-1"}),
                     "v": (("time", "eta_v", "xi_v"), v, {"units": "m s-1"})}, coords={"time": ("time", t)})
    path = tmp_path / "roms.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    with pytest.raises(ConfigError, match="no coordinate values"):
        FileCurrent(path=str(path), centre=(0.0, 0.0), seconds_per_step=60.0, steps=3)
