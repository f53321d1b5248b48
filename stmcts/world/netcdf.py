"""An ocean current read from a NetCDF file (CF conventions: HYCOM, Copernicus Marine, ROMS).

The file holds eastward and northward velocity u, v [m/s] on a longitude/latitude (or x/y [m])
grid with a time axis. The mission's field [lo, hi]² is placed on the file as follows:

* **Box.** The field's centre is `centre` (lon, lat in degrees, or x, y in metres for an x/y
  file), and its width stands for `box_size` metres of real water (default: the field's own
  width, 1:1). Longitude/latitude are mapped to local metres by the equirectangular projection
  about the centre, x = R cos(lat₀) (lon − lon₀) π/180, y = R (lat − lat₀) π/180, R = 6,371 km
  (good to 0.1% over tens of kilometres). One field metre is box_size / width real metres.
* **Time.** Step t is the instant `start` + t · `seconds_per_step` (`start`: an ISO time, or the
  file's first time). The time axis must hold dates (CF units "<unit> since <date>"). A velocity
  v [m/s] becomes v · seconds_per_step / scale field metres per step.
* **Files.** `path` is one file, a glob or a list (a file a day, say), joined along time. Units
  the file does not give as CF attributes (``units``) come from the config: `units` for u and v,
  `time_units` for the time axis.
* **Interpolation.** Bilinear in space on the file's grid, linear in time. Land and missing
  values (NaN or the variable's _FillValue) count as zero velocity.
* **Land.** A node without a velocity at every time of the mission is land (one missing at some
  times only is water of velocity 0 then). A point is over
  water where the bilinear interpolant of the water nodes (1) and land nodes (0) is at least ½
  (:meth:`FileCurrent.water`); :meth:`FileCurrent.land` rasterises that on the grid, for the
  robot (land is an obstacle) and the spill (it stops at the coast).
* **Staggered grids.** u and v may lie on different coordinates (an Arakawa C grid: u on the
  cells' east and west faces, v on their north and south faces). Each is then interpolated
  bilinearly on its own grid to the union of both grids' nodes where both are defined; bilinear
  interpolation on that finer grid reproduces each component's own bilinear interpolant.
* **Checks** (:func:`check_velocities`, before anything runs). The part of the file the mission
  reads, over its time span, must hold a velocity in at least MIN_DATA_FRACTION of its cells at
  every time, no speed above MAX_SPEED, and, once mapped to field metres, no speed above one
  field width a step.

NetCDF-3 files are read with xarray and scipy; NetCDF-4 (HDF5) files need the optional extra
``pip install 'stmcts[data]'`` (h5netcdf).
"""

from __future__ import annotations

import glob
import logging
import math
import re
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from stmcts.components import ConfigError, check, finite, positive
from stmcts.world.grid import Grid
from stmcts.world.land import Land

log = logging.getLogger("stmcts")
EARTH_RADIUS = 6_371_000.0  # [m]
#: [m/s] No ocean current is faster: the strongest tidal races peak near it, the Gulf Stream at
#: about 2.5. Above it is an undeclared fill value (-9999, 1e30) or a wrong unit.
MAX_SPEED = 10.0
#: The cells around the mission's box that must hold a velocity at each of the mission's times.
MIN_DATA_FRACTION = 0.5
#: [m] box_size: from a metre of water to half the Earth's circumference.
BOX_SIZE_RANGE = (1.0, 2.0e7)
U_NAMES = ("u", "uo", "water_u", "ucur", "u_velocity", "eastward_velocity")
V_NAMES = ("v", "vo", "water_v", "vcur", "v_velocity", "northward_velocity")
U_STANDARD = ("eastward_sea_water_velocity", "surface_eastward_sea_water_velocity", "eastward_velocity")
V_STANDARD = ("northward_sea_water_velocity", "surface_northward_sea_water_velocity", "northward_velocity")
VELOCITY_UNITS = {"m s-1": 1.0, "m/s": 1.0, "m s^-1": 1.0, "meter second-1": 1.0, "meters second-1": 1.0,
                  "meters/second": 1.0, "metre second-1": 1.0, "ms-1": 1.0, "m.s-1": 1.0,
                  "cm s-1": 0.01, "cm/s": 0.01, "centimeter second-1": 0.01}
#: axis: (its CF `axis` attribute, coordinate names, CF standard names). A name's staggering
#: suffix (lon_u, xi_v, eta_rho) is dropped before it is compared.
AXES = {
    "time": ("t", ("time", "t"), ("time",)),
    "x": ("x", ("lon", "longitude", "x", "xi", "nav_lon"), ("longitude", "projection_x_coordinate", "grid_longitude")),
    "y": ("y", ("lat", "latitude", "y", "eta", "nav_lat"), ("latitude", "projection_y_coordinate", "grid_latitude")),
}
_STAGGER_SUFFIX = re.compile(r"_(u|v|rho|psi)$")
_CACHE: dict[tuple, Any] = {}


def resolve_path(path: str) -> Path:
    """A file path; 'pkg:NAME' names a file shipped in stmcts/data/. A relative path is relative
    to the folder the command was run in, also inside a job that runs elsewhere (Hydra's
    ``hydra.job.chdir=true``, a launcher's worker)."""
    if path.startswith("pkg:"):
        return Path(str(files("stmcts").joinpath("data", path[4:])))
    p = Path(path).expanduser()
    return p if p.is_absolute() else _original_cwd() / p


def resolve_paths(path: str | list[str] | tuple[str, ...], key: str = "path") -> list[Path]:
    """The files `path` names: one path, a glob (``*``, ``?``, ``[...]``; its matches in name
    order), or a list of either, each as :func:`resolve_path` reads it."""
    items = [path] if isinstance(path, str) else list(path)
    check(len(items) >= 1 and all(isinstance(p, str) and p for p in items), key, path,
          "a file path, a glob or a list of them")
    out: list[Path] = []
    for item in items:
        p = resolve_path(item)
        if any(c in item for c in "*?["):
            matches = sorted(Path(m) for m in glob.glob(str(p)))
            if not matches:
                raise ConfigError(key, item, f"a glob that matches files ({p} matches none)")
            out.extend(matches)
        else:
            out.append(p)
    return out


def _original_cwd() -> Path:
    """The folder the command was run in: Hydra's runtime.cwd inside a job, else this process's."""
    try:
        from hydra.core.hydra_config import HydraConfig

        if HydraConfig.initialized() and HydraConfig.get().runtime.cwd:
            return Path(HydraConfig.get().runtime.cwd)
    except Exception:  # noqa: BLE001 - no Hydra, or a config without its runtime: this process's folder
        pass
    return Path.cwd()


def _open(path: Path, key: str):
    """The dataset of one file, its values masked and scaled, its times not yet decoded."""
    import xarray as xr

    if not path.is_file():
        raise ConfigError(key, str(path), "an existing NetCDF file")
    if _is_hdf5(path) and not _hdf5_reader():
        raise ConfigError(key, message=f"{path} is NetCDF-4 (HDF5), which needs the data extra: pip install 'stmcts[data]'")
    try:
        return xr.open_dataset(path, mask_and_scale=True, decode_times=False)
    except Exception as e:  # noqa: BLE001 - xarray raises many types for an unreadable file
        first = str(e).splitlines()[0] if str(e) else ""
        raise ConfigError(key, message=f"cannot read {path} as NetCDF ({type(e).__name__}: {first})") from None


def _is_hdf5(path: Path) -> bool:
    """Whether the file starts with HDF5's signature (NetCDF-4 files do; NetCDF-3 ones, 'CDF')."""
    try:
        with open(path, "rb") as f:
            return f.read(8) == b"\x89HDF\r\n\x1a\n"
    except OSError:
        return False


def _hdf5_reader() -> bool:
    """Whether a reader of NetCDF-4 files for xarray is installed (h5netcdf, or netCDF4)."""
    for name in ("h5netcdf", "netCDF4"):
        try:
            __import__(name)
            return True
        except ImportError:
            continue
    return False


def _is_axis(ds, d: str, axis: str) -> bool:
    """Whether dimension d of ds lies along `axis` (AXES), by its name (less a staggering
    suffix), its coordinate's standard name or its axis attribute."""
    attr, names, standard = AXES[axis]
    a = ds[d].attrs if d in ds.variables else {}
    return _STAGGER_SUFFIX.sub("", d.lower()) in names or a.get("standard_name") in standard or str(a.get("axis", "")).lower() == attr


def _time_dim(ds) -> str | None:
    """The dataset's time dimension (None: none)."""
    return next((d for d in ds.dims if _is_axis(ds, d, "time")), None)


def _decode_times(ds, tdim: str | None, path: Path, key: str, time_units: str | None):
    """`ds` with its times decoded; a time axis without a CF ``units`` attribute takes
    `time_units` (a file's own units win)."""
    import xarray as xr

    if tdim is not None and "units" not in ds[tdim].attrs and time_units is not None:
        ds[tdim].attrs["units"] = time_units
    try:
        return xr.decode_cf(ds, mask_and_scale=False, decode_times=True)
    except Exception as e:  # noqa: BLE001 - a time unit xarray cannot read
        why = str(e).splitlines()[0].split(" Try opening")[0] if str(e) else type(e).__name__
        raise ConfigError("time_units" if time_units is not None else key,
                          message=f"{path}: cannot decode its times ({why})") from None


def _open_all(paths: list[Path], key: str, time_units: str | None):
    """One dataset of the files `paths` (one or more, e.g. a file a day), each with its times
    decoded by its own units (:func:`_decode_times`), joined along time and sorted by it. Every
    file must hold the same grid and variables, and no two the same time."""
    import xarray as xr

    parts = [_open(p, key) for p in paths]
    try:
        first = parts[0]
        tdim = _time_dim(first)
        if len(parts) > 1 and tdim is None:
            raise ConfigError(key, message=f"{paths[0]}: no time axis, so the files cannot be joined in time")
        for p, ds in zip(paths[1:], parts[1:]):
            if set(ds.data_vars) != set(first.data_vars):
                raise ConfigError(key, message=f"{p}: its variables {sorted(ds.data_vars)} are not those of "
                                               f"{paths[0]} ({sorted(first.data_vars)})")
            for c in first.coords:
                if c != tdim and (c not in ds.coords or not np.array_equal(ds[c].values, first[c].values)):
                    raise ConfigError(key, message=f"{p}: its {c!r} axis differs from that of {paths[0]}")
        decoded = [_decode_times(ds, tdim, p, key, time_units) for p, ds in zip(paths, parts)]
        if len(parts) == 1:
            return decoded[0]
        dates = [np.issubdtype(d[tdim].dtype, np.datetime64) for d in decoded]
        if not all(dates):
            p, d = paths[dates.index(False)], decoded[dates.index(False)]
            raise ConfigError("time_units", message=f"{p}: the time axis {tdim!r} is not dates (attributes {dict(d[tdim].attrs)}); "
                                                    "give its unit, '<unit> since <date>', in time_units")
        owner: dict = {}
        for p, d in zip(paths, decoded):
            for t in np.atleast_1d(d[tdim].values):
                if t in owner:
                    raise ConfigError(key, message=f"{owner[t]} and {p} hold the same time, {iso(t)}")
                owner[t] = p
        ds = xr.concat(decoded, dim=tdim, data_vars="minimal", coords="minimal", compat="override", join="override")
        return ds.sortby(tdim).load()
    finally:
        if len(parts) > 1:
            for p in parts:
                p.close()


def _find_var(ds, name: str, names: tuple, standard: tuple, key: str, path: Path):
    """The variable `name`; for the default name, also one with the CF standard name or a common
    product's name (uo, water_u, ...)."""
    if name in ds.variables:
        return ds[name]
    if name != names[0]:
        raise ConfigError(key, name, f"a variable of {sorted(ds.data_vars)} in {path}")
    for v in ds.data_vars.values():
        if v.attrs.get("standard_name") in standard:
            return v
    for n in names:
        if n in ds.variables:
            return ds[n]
    raise ConfigError(key, name, f"a variable of {sorted(ds.data_vars)} in {path} (or one with standard_name {standard[0]})")


def _axis_dim(ds, var, axis: str, path: Path) -> str:
    """The dimension of `var` along `axis` (AXES), by name, standard name or axis attribute."""
    for d in var.dims:
        if _is_axis(ds, d, axis):
            return d
    raise ConfigError("path", message=f"{path}: variable {var.name!r} has no {AXES[axis][1][0]} coordinate among {list(var.dims)}")


@dataclass(frozen=True)
class _Component:
    """One velocity component as the file holds it: `data` (time, y, x) at the chosen level, in
    m/s once multiplied by `factor`, on the grid xs (nx,) × ys (ny,) [degrees or m]."""

    data: Any  # an xarray DataArray, read lazily
    dims: tuple[str, str, str]  # (time, y, x)
    times: np.ndarray
    xs: np.ndarray
    ys: np.ndarray
    geographic: bool
    factor: float


def _component(ds, var, key: str, depth_index: int, path: Path, config_units: str | None) -> _Component:
    if "units" in var.attrs:
        units = str(var.attrs["units"]).strip()
    elif config_units is not None:
        units = config_units.strip()
        if units not in VELOCITY_UNITS:
            raise ConfigError("units", config_units, f"a velocity unit: one of {sorted(VELOCITY_UNITS)}")
    else:
        raise ConfigError("units", None, f"the unit of {var.name!r}, which {path} does not give in a CF 'units' attribute "
                                         f"(its attributes: {dict(var.attrs)}), e.g. 'm s-1'")
    if units not in VELOCITY_UNITS:
        raise ConfigError(key, message=f"{path}: variable {var.name!r} has units {units!r}, not a velocity "
                                       f"(allowed: m s-1, m/s, cm s-1, ...)")
    if not np.issubdtype(var.dtype, np.number):
        raise ConfigError(key, message=f"{path}: variable {var.name!r} holds {var.dtype}, not numbers")
    tdim, xdim, ydim = (_axis_dim(ds, var, a, path) for a in ("time", "x", "y"))
    others = [d for d in var.dims if d not in (tdim, xdim, ydim)]
    if not others:
        check(depth_index == 0, "depth_index", depth_index, f"0: the variable {var.name!r} of {path} has no depth axis")
    for d in others:
        n = ds.sizes[d]
        check(0 <= depth_index < n, "depth_index", depth_index, f"a level of the {d!r} axis of {path}, 0 to {n - 1}")
    axes = []
    for d in (xdim, ydim):
        if d not in ds.variables:  # a dimension without values: its indices are not positions
            raise ConfigError("path", message=f"{path}: the {d!r} axis of {var.name!r} has no coordinate values "
                                              "(a grid given by dimensions alone cannot be placed)")
        try:
            a = np.asarray(ds[d].values, dtype=float)
        except (TypeError, ValueError):
            a = np.array([np.nan])
        if a.size < 2 or not np.all(np.diff(a) > 0):
            raise ConfigError("path", message=f"coordinate {d!r} of {path} is not increasing")
        axes.append(a)
    geographic = xdim.lower().startswith(("lon", "longitude", "nav_lon")) or str(ds[xdim].attrs.get("units", "")).startswith("degree")
    return _Component(var.isel({d: depth_index for d in others}).transpose(tdim, ydim, xdim), (tdim, ydim, xdim),
                      ds[tdim].values, axes[0], axes[1], geographic, VELOCITY_UNITS[units])


def _common_axis(a: np.ndarray, b: np.ndarray, name: str, path: Path) -> np.ndarray:
    """The nodes of two increasing axes where both are defined: a itself if they are equal."""
    if np.array_equal(a, b):
        return a
    both = np.union1d(a, b)
    both = both[(both >= max(a[0], b[0])) & (both <= min(a[-1], b[-1]))]
    if both.size < 2:
        raise ConfigError("path", message=f"{path}: u and v share no stretch of the {name} axis")
    return both


def _cover(src: np.ndarray, dst: np.ndarray) -> slice:
    """The nodes of `src` (increasing) that bracket dst[0] .. dst[-1]."""
    i0 = max(int(np.searchsorted(src, dst[0], side="right")) - 1, 0)
    i1 = min(int(np.searchsorted(src, dst[-1], side="left")) + 1, src.size)
    return slice(i0, i1)


def _linear_along(F: np.ndarray, src: np.ndarray, dst: np.ndarray, axis: int) -> np.ndarray:
    """F sampled at the nodes src along `axis`, linearly interpolated to dst (within src). At a
    node of src the value is that node's exactly, so a missing neighbour does not spread."""
    i = np.clip(np.searchsorted(src, dst, side="right") - 1, 0, src.size - 2)
    w = (dst - src[i]) / (src[i + 1] - src[i])
    shape = [1] * F.ndim
    shape[axis] = -1
    w = w.reshape(shape)
    a, b = np.take(F, i, axis=axis), np.take(F, i + 1, axis=axis)
    return np.where(w == 0.0, a, np.where(w == 1.0, b, (1.0 - w) * a + w * b))


def _sample(c: _Component, times: slice, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """(nt, ny, nx) velocity [m/s] of component c at the nodes xs × ys [file coordinates], which
    lie within its grid (bilinear on its own grid; its own values where the nodes are its own)."""
    tdim, ydim, xdim = c.dims
    jx, jy = _cover(c.xs, xs), _cover(c.ys, ys)
    F = np.asarray(c.data.isel({tdim: times, ydim: jy, xdim: jx}).values, dtype=float) * c.factor
    if not np.array_equal(c.xs[jx], xs):
        F = _linear_along(F, c.xs[jx], xs, axis=2)
    if not np.array_equal(c.ys[jy], ys):
        F = _linear_along(F, c.ys[jy], ys, axis=1)
    return F


def iso(t) -> str:
    """An instant as an ISO string, to the second."""
    return str(np.datetime_as_string(np.datetime64(t, "s")))


def check_velocities(U: np.ndarray, V: np.ndarray, times: np.ndarray, path: Path, to_field: float, width: float,
                     key: str, mapping: str) -> None:
    """Refuse, with a ConfigError naming `path` and the check, velocities U, V (nt, ny, nx) [m/s]
    at `times` (nt,) that a mission cannot use (NaN: missing):

    * fewer than MIN_DATA_FRACTION of the cells holding a velocity at some time;
    * a speed above MAX_SPEED;
    * a speed above `width` [field m] a step once multiplied by `to_field` [field m a step per
      m/s]; `key` and `mapping` name the keys that set `to_field`.

    Interpolation in space and time takes convex combinations of these nodes, so the bounds hold
    wherever the current is evaluated.
    """
    ok = ~(np.isnan(U) | np.isnan(V))
    counts = ok.reshape(ok.shape[0], -1).sum(axis=1)
    k = int(np.argmin(counts))
    cells = U[0].size
    if counts[k] < MIN_DATA_FRACTION * cells:
        raise ConfigError("path", message=f"{path}: only {counts[k]} of the {cells} grid cells around the mission's box hold a "
                                          f"velocity at {iso(times[k])} (the others NaN or _FillValue); at least "
                                          f"{MIN_DATA_FRACTION:.0%} must, at every time of the mission")
    speed = np.hypot(np.where(ok, U, 0.0), np.where(ok, V, 0.0))
    top = float(speed.max())
    if not top <= MAX_SPEED:
        n = int(np.count_nonzero(~(speed <= MAX_SPEED)))
        raise ConfigError("path", message=f"{path}: speeds up to {top:.3g} m/s ({n} values around the mission's box), above "
                                          f"the {MAX_SPEED:g} m/s of the fastest ocean currents: a fill value without a "
                                          f"_FillValue attribute, or a wrong unit?")
    if top * to_field > width:
        raise ConfigError(key, message=f"{path}: its top speed, {top:.3g} m/s, is {top * to_field:.3g} field m a step with "
                                       f"{mapping}: more than the field's width ({width:g} m) a step")


@dataclass(frozen=True)
class FileCurrent:
    """v(t, x) [field metres per step] from u, v [m/s] in a NetCDF file (module docstring)."""

    # a file, a glob ("pkg:agulhas/*.nc": the files in name order, e.g. one a day) or a list of
    # them; relative: to the folder the command is run in
    path: Any = "pkg:netcdf_example/truth.nc"
    u: str = "u"  # variable names; CF standard names and common product names are recognised too
    v: str = "v"
    units: str | None = None  # u's and v's unit where the file gives no CF 'units' (e.g. "m s-1")
    time_units: str | None = None  # the time axis's where the file gives none (e.g. "days since 1900-01-01")
    centre: tuple[float, float] = (-70.70, 41.50)  # (lon, lat) [deg], or (x, y) [m] for an x/y file; the shipped example's
    box_size: float | None = None  # [m] of water the field's width stands for; null: the field's width
    start: str | None = None  # ISO time of step 0; null: the file's first time
    seconds_per_step: float = 12.5  # a robot at 1 m/s covers a step's 12.5 m in 12.5 s
    domain: tuple[float, float] = (-75.0, 75.0)  # the field [m] (scenarios set it to env.bounds)
    steps: int = 60  # the mission's length, to check the time span (scenarios set it to mission.steps)
    depth_index: int = 0  # the level, if the variables have a depth axis (0: the first, usually the surface)

    def __post_init__(self) -> None:
        check(all(finite(c) for c in self.centre), "centre", self.centre, "two finite numbers")
        if self.box_size is not None:
            lo, hi = BOX_SIZE_RANGE
            check(finite(self.box_size) and lo <= self.box_size <= hi, "box_size", self.box_size,
                  f"null or a width of water in [{lo:g}, {hi:g}] m")
        positive("seconds_per_step", self.seconds_per_step)
        lo, hi = self.domain
        check(finite(lo) and finite(hi) and lo < hi, "domain", self.domain, "[lo, hi] with lo < hi")
        check(self.steps >= 1, "steps", self.steps, "an integer >= 1")
        paths = resolve_paths(self.path)
        versions = []
        for p in paths:  # each file's size and time too: a file rewritten under the same name is read again
            try:
                st = p.stat()
                versions.append((str(p), st.st_size, st.st_mtime_ns))
            except OSError:
                versions.append((str(p), None))
        key = (tuple(versions), self.u, self.v, self.units, self.time_units, tuple(self.centre), self.box_size, self.start,
               self.seconds_per_step, tuple(self.domain), self.steps, self.depth_index)
        if key not in _CACHE:
            _CACHE[key] = self._load(paths)
        object.__setattr__(self, "_data", _CACHE[key])

    # ------------------------------------------------------------------------------------------
    def _load(self, paths: list[Path]) -> dict:
        ds = _open_all(paths, "path", self.time_units)
        path = paths[0] if len(paths) == 1 else Path(f"{paths[0]} (and {len(paths) - 1} more)")
        try:
            uvar = _find_var(ds, self.u, U_NAMES, U_STANDARD, "u", path)
            vvar = _find_var(ds, self.v, V_NAMES, V_STANDARD, "v", path)
            if uvar.name == vvar.name:
                raise ConfigError("v", self.v, f"another variable than u's ({uvar.name!r}) of {path}: u and v are the two components")
            u = _component(ds, uvar, "u", self.depth_index, path, self.units)
            v = _component(ds, vvar, "v", self.depth_index, path, self.units)
            if not np.array_equal(u.times, v.times):
                raise ConfigError("path", message=f"{path}: u and v have different time axes")
            if u.geographic != v.geographic:
                raise ConfigError("path", message=f"{path}: one of u and v is on longitude/latitude, the other on x/y")
            times, geographic = u.times, u.geographic
            xs = _common_axis(u.xs, v.xs, "x", path)
            ys = _common_axis(u.ys, v.ys, "y", path)
            t_sec = self._seconds(times, u.dims[0], ds, path)
            if t_sec.size > 1 and not np.all(np.diff(t_sec) > 0):
                raise ConfigError("path", message=f"the time axis {u.dims[0]!r} of {path} is not increasing")
            # box in the file's coordinates
            lo, hi = self.domain
            width = hi - lo
            size = self.box_size if self.box_size is not None else width
            scale = size / width  # real metres per field metre
            cx, cy = self.centre
            if geographic:
                mx = EARTH_RADIUS * math.cos(math.radians(cy)) * math.pi / 180.0  # metres per degree of lon
                my = EARTH_RADIUS * math.pi / 180.0
            else:
                mx = my = 1.0
            gx = (xs - cx) * mx / scale  # file grid in field metres about the centre
            gy = (ys - cy) * my / scale
            fx, fy = 0.5 * (lo + hi), 0.5 * (lo + hi)
            gx, gy = gx + fx, gy + fy  # field coordinates of the file's grid
            if gx[0] > lo or gx[-1] < hi or gy[0] > lo or gy[-1] < hi:
                self._refuse_box(xs, ys, mx, my, size, geographic, path)
            t0 = self._start_seconds(times, path)
            t_end = t0 + self.steps * self.seconds_per_step
            self._check_span(times, t_sec, t0, t_end, path)
            # the part of the grid the mission needs (one cell of margin), over the mission's time span
            ix = slice(max(int(np.searchsorted(gx, lo)) - 2, 0), min(int(np.searchsorted(gx, hi)) + 2, gx.size))
            iy = slice(max(int(np.searchsorted(gy, lo)) - 2, 0), min(int(np.searchsorted(gy, hi)) + 2, gy.size))
            k0 = max(int(np.searchsorted(t_sec, t0, side="right")) - 1, 0)
            k1 = min(int(np.searchsorted(t_sec, t_end, side="left")) + 1, t_sec.size)
            U = _sample(u, slice(k0, k1), xs[ix], ys[iy])
            V = _sample(v, slice(k0, k1), xs[ix], ys[iy])
        finally:
            ds.close()
        to_field = self.seconds_per_step / scale  # m/s -> field metres per step
        mapping = (f"box_size={self.box_size:g} m, seconds_per_step={self.seconds_per_step:g} s" if self.box_size is not None
                   else f"seconds_per_step={self.seconds_per_step:g} s, box_size=null (the field's {width:g} m)")
        check_velocities(U, V, times[k0:k1], path, to_field, width, "box_size" if self.box_size is not None else "seconds_per_step",
                         mapping)
        masked = np.isnan(U) | np.isnan(V)
        cells = masked.any(axis=0)  # missing at some time of the mission: velocity 0 then
        land = masked.all(axis=0)  # missing at every time: land
        U = np.where(masked, 0.0, U)
        V = np.where(masked, 0.0, V)
        return dict(gx=gx[ix], gy=gy[iy], t=t_sec[k0:k1] - t0, U=U * to_field, V=V * to_field, masked=int(cells.sum()),
                    water=(~land).astype(float), land=int(land.sum()), start=times[0] + np.timedelta64(int(round(t0 * 1e9)), "ns"))

    @staticmethod
    def _seconds(times: np.ndarray, tdim: str, ds, path: Path) -> np.ndarray:
        """The file's times [s] from its first; the axis must hold dates (a number of hours, with
        no date, is not read as anything)."""
        if np.issubdtype(times.dtype, np.datetime64):
            return (times - times[0]).astype("timedelta64[ns]").astype(np.int64) / 1e9
        t = ds[tdim]
        units = t.attrs.get("units", t.encoding.get("units"))
        calendar = t.attrs.get("calendar", t.encoding.get("calendar"))
        what = f"calendar {calendar!r}, units {units!r}" if times.dtype == object else f"units {units!r}"
        raise ConfigError("time_units", message=f"{path}: the time axis {tdim!r} is not dates in the standard calendar ({what}, "
                                                f"attributes {dict(t.attrs)}); give its unit, '<unit> since <date>', in "
                                                "time_units, e.g. 'hours since 2026-01-01'")

    def _start_seconds(self, times: np.ndarray, path: Path) -> float:
        if self.start is None:
            return 0.0
        try:
            t = np.datetime64(self.start, "ns")
        except ValueError:
            raise ConfigError("start", self.start, "an ISO time such as 2026-06-01T12:00") from None
        return float((t - times[0]).astype("timedelta64[ns]").astype(np.int64)) / 1e9

    def _check_span(self, times: np.ndarray, t_sec: np.ndarray, t0: float, t_end: float, path: Path) -> None:
        """The mission's steps lie within the file's time axis: `start` in it, then the steps."""
        span = f"{iso(times[0])} to {iso(times[-1])}"
        if t0 < t_sec[0] - 1e-6 or t0 > t_sec[-1] + 1e-6:
            raise ConfigError("start", self.start, f"a time within the time axis of {path} ({span})")
        if t_end > t_sec[-1] + 1e-6:
            fit = int((t_sec[-1] - t0 + 1e-6) // self.seconds_per_step)
            begin = iso(times[0] + np.timedelta64(int(round(t0 * 1e9)), "ns"))
            raise ConfigError("", message=f"mission.steps={self.steps}: {self.steps} steps of {self.seconds_per_step:g} s from "
                                          f"{begin} run past the last time of {path} ({span}); at most {fit} from this start")

    def _refuse_box(self, xs, ys, mx: float, my: float, size: float, geographic: bool, path: Path) -> None:
        extent = min((xs[-1] - xs[0]) * abs(mx), (ys[-1] - ys[0]) * my)  # [m] of water the grid spans
        grid = (f"{'lon' if geographic else 'x'} {xs[0]:g}..{xs[-1]:g}, {'lat' if geographic else 'y'} {ys[0]:g}..{ys[-1]:g}")
        if size > extent:
            raise ConfigError("box_size", self.box_size, f"a box of at most the {extent:.4g} m the grid of {path} spans ({grid})")
        raise ConfigError("centre", list(self.centre), f"a box of {size:g} m that the file's grid covers ({grid}, {path})")

    # ------------------------------------------------------------------------------------------
    @property
    def masked_cells(self) -> int:
        return self._data["masked"]

    @property
    def start_time(self) -> np.datetime64:
        """The instant of step 0."""
        return self._data["start"]

    @property
    def analysis_times(self) -> np.ndarray:
        """[s] from step 0: the file times loaded for the mission (from the latest one at or
        before step 0 to the first at or after its end)."""
        return self._data["t"]

    def analysis(self, k: int, xy: np.ndarray) -> np.ndarray:
        """(n, 2) [field m per step]: the k-th loaded file time's field (:attr:`analysis_times`)
        at points xy (n, 2), bilinear in space."""
        d = self._data
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.column_stack([bilinear_rect(d["U"][k], d["gx"], d["gy"], xy), bilinear_rect(d["V"][k], d["gx"], d["gy"], xy)])

    def water(self, xy: np.ndarray) -> np.ndarray:
        """(n,) bool: points xy (n, 2) [field m] over water, where the bilinear interpolant of the
        file's water nodes (1) and land nodes (0: no velocity at any time of the mission) is at
        least ½, so the coast runs halfway between a water node and a land node."""
        d = self._data
        return bilinear_rect(d["water"], d["gx"], d["gy"], np.asarray(xy, dtype=float).reshape(-1, 2)) >= 0.5

    def land(self, grid: Grid) -> Land | None:
        """The land on `grid` (cells whose centre is not over :meth:`water`); None without any."""
        if not self._data["land"]:
            return None
        cells = ~self.water(grid.points()).reshape(grid.shape)
        return Land(grid, cells) if cells.any() else None

    def __call__(self, t: int, xy: np.ndarray) -> np.ndarray:
        d = self._data
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        tt = float(t) * self.seconds_per_step
        ts = d["t"]
        if ts.size == 1:
            k, a = 0, 0.0
        else:
            k = int(np.clip(np.searchsorted(ts, tt, side="right") - 1, 0, ts.size - 2))
            a = float(np.clip((tt - ts[k]) / (ts[k + 1] - ts[k]), 0.0, 1.0))
        out = np.empty((xy.shape[0], 2))
        for c, F in enumerate((d["U"], d["V"])):
            f0 = bilinear_rect(F[k], d["gx"], d["gy"], xy)
            out[:, c] = f0 if a == 0.0 or ts.size == 1 else (1 - a) * f0 + a * bilinear_rect(F[k + 1], d["gx"], d["gy"], xy)
        return out


def bilinear_rect(F: np.ndarray, gx: np.ndarray, gy: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of F (ny, nx) on the rectangular grid gx (nx,), gy (ny,), clamped."""
    x = np.clip(xy[:, 0], gx[0], gx[-1])
    y = np.clip(xy[:, 1], gy[0], gy[-1])
    i = np.clip(np.searchsorted(gx, x, side="right") - 1, 0, gx.size - 2)
    j = np.clip(np.searchsorted(gy, y, side="right") - 1, 0, gy.size - 2)
    fx = (x - gx[i]) / (gx[i + 1] - gx[i])
    fy = (y - gy[j]) / (gy[j + 1] - gy[j])
    return ((1 - fx) * (1 - fy) * F[j, i] + fx * (1 - fy) * F[j, i + 1] + (1 - fx) * fy * F[j + 1, i]
            + fx * fy * F[j + 1, i + 1])

