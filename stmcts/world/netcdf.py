"""An ocean current read from a NetCDF file (CF conventions: HYCOM, Copernicus Marine, ROMS).

The file holds eastward and northward velocity u, v [m/s] on a longitude/latitude (or x/y [m])
grid with a time axis. The mission's field [lo, hi]² is placed on the file as follows:

* **Box.** The field's centre is `centre` (lon, lat in degrees, or x, y in metres for an x/y
  file), and its width stands for `box_size` metres of real water (default: the field's own
  width, 1:1). Longitude/latitude are mapped to local metres by the equirectangular projection
  about the centre, x = R cos(lat₀) (lon − lon₀) π/180, y = R (lat − lat₀) π/180, R = 6,371 km
  (good to 0.1% over tens of kilometres). One field metre is box_size / width real metres.
* **Time.** Step t is the instant `start` + t · `seconds_per_step` (`start`: an ISO time, or the
  file's first time). A velocity v [m/s] becomes v · seconds_per_step / scale field metres per
  step.
* **Interpolation.** Bilinear in space on the file's grid, linear in time. Land and missing
  values (NaN or the variable's _FillValue) count as zero velocity; one warning counts the
  masked cells of the box over the mission.

Needs the optional extra ``pip install 'stmcts[data]'`` (xarray with h5netcdf); without it,
building this current is a one-line error saying so.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from stmcts.components import ConfigError, check, finite, positive

log = logging.getLogger("stmcts")
EARTH_RADIUS = 6_371_000.0  # [m]
U_NAMES = ("u", "uo", "water_u", "ucur", "u_velocity", "eastward_velocity")
V_NAMES = ("v", "vo", "water_v", "vcur", "v_velocity", "northward_velocity")
U_STANDARD = ("eastward_sea_water_velocity", "surface_eastward_sea_water_velocity", "eastward_velocity")
V_STANDARD = ("northward_sea_water_velocity", "surface_northward_sea_water_velocity", "northward_velocity")
VELOCITY_UNITS = {"m s-1": 1.0, "m/s": 1.0, "m s^-1": 1.0, "meter second-1": 1.0, "meters second-1": 1.0,
                  "meters/second": 1.0, "metre second-1": 1.0, "ms-1": 1.0, "m.s-1": 1.0,
                  "cm s-1": 0.01, "cm/s": 0.01, "centimeter second-1": 0.01}
_CACHE: dict[tuple, Any] = {}


def resolve_path(path: str) -> Path:
    """A file path; 'pkg:NAME' names a file shipped in stmcts/data/."""
    if path.startswith("pkg:"):
        return Path(str(files("stmcts").joinpath("data", path[4:])))
    return Path(path).expanduser()


def _open(path: Path, key: str):
    try:
        import xarray as xr
    except ImportError:
        raise ConfigError(key, message="reading currents from files needs the data extra: pip install 'stmcts[data]'") from None
    if not path.is_file():
        raise ConfigError(key, str(path), "an existing NetCDF file")
    try:
        return xr.open_dataset(path, mask_and_scale=True, decode_times=True)
    except Exception as e:  # noqa: BLE001 - xarray raises many types for an unreadable file
        raise ConfigError(key, message=f"cannot read {path} as NetCDF ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None


def _find_var(ds, name: str, names: tuple, standard: tuple, key: str):
    """The variable `name`; for the default name, also one with the CF standard name or a common
    product's name (uo, water_u, ...)."""
    if name in ds.variables:
        return ds[name]
    if name != names[0]:
        raise ConfigError(key, name, f"a variable of {sorted(ds.data_vars)}")
    for v in ds.data_vars.values():
        if v.attrs.get("standard_name") in standard:
            return v
    for n in names:
        if n in ds.variables:
            return ds[n]
    raise ConfigError(key, name, f"a variable of {sorted(ds.data_vars)} (or one with standard_name {standard[0]})")


def _coord(ds, var, candidates: tuple, key: str) -> str:
    for c in var.dims:
        if c.lower() in candidates or ds[c].attrs.get("standard_name") in candidates or ds[c].attrs.get("axis", "").lower() in candidates:
            return c
    raise ConfigError(key, message=f"no {candidates[0]} coordinate among {list(var.dims)}")


@dataclass(frozen=True)
class FileCurrent:
    """v(t, x) [field metres per step] from u, v [m/s] in a NetCDF file (module docstring)."""

    path: str = "pkg:netcdf_example/truth.nc"
    u: str = "u"  # variable names; CF standard names and common product names are recognised too
    v: str = "v"
    centre: tuple[float, float] = (0.0, 0.0)  # (lon, lat) [deg], or (x, y) [m] for an x/y file
    box_size: float | None = None  # [m] of water the field's width stands for; null: the field's width
    start: str | None = None  # ISO time of step 0; null: the file's first time
    seconds_per_step: float = 12.5  # a robot at 1 m/s covers a step's 12.5 m in 12.5 s
    domain: tuple[float, float] = (-75.0, 75.0)  # the field [m] (scenarios set it to env.bounds)
    steps: int = 60  # the mission's length, to check the time span (scenarios set it to mission.steps)
    depth_index: int = 0  # the level, if the variables have a depth axis (0: the first, usually the surface)

    def __post_init__(self) -> None:
        check(all(finite(c) for c in self.centre), "centre", self.centre, "two finite numbers")
        if self.box_size is not None:
            positive("box_size", self.box_size)
        positive("seconds_per_step", self.seconds_per_step)
        lo, hi = self.domain
        check(finite(lo) and finite(hi) and lo < hi, "domain", self.domain, "[lo, hi] with lo < hi")
        check(self.steps >= 1, "steps", self.steps, "an integer >= 1")
        key = (self.path, self.u, self.v, tuple(self.centre), self.box_size, self.start, self.seconds_per_step,
               tuple(self.domain), self.steps, self.depth_index)
        if key not in _CACHE:
            _CACHE[key] = self._load()
        object.__setattr__(self, "_data", _CACHE[key])

    # ------------------------------------------------------------------------------------------
    def _load(self) -> dict:
        path = resolve_path(self.path)
        ds = _open(path, "path")
        try:
            u = _find_var(ds, self.u, U_NAMES, U_STANDARD, "u")
            v = _find_var(ds, self.v, V_NAMES, V_STANDARD, "v")
            factor = []
            for var, name in ((u, "u"), (v, "v")):
                units = str(var.attrs.get("units", "")).strip()
                if units not in VELOCITY_UNITS:
                    raise ConfigError(name, message=f"variable {var.name!r} has units {units!r}, not a velocity "
                                                    f"(allowed: m s-1, m/s, cm s-1, ...)")
                factor.append(VELOCITY_UNITS[units])
            tdim = _coord(ds, u, ("time", "t"), "path")
            xdim = _coord(ds, u, ("lon", "longitude", "x", "xi_rho", "nav_lon"), "path")
            ydim = _coord(ds, u, ("lat", "latitude", "y", "eta_rho", "nav_lat"), "path")
            geographic = xdim.lower() in ("lon", "longitude", "nav_lon") or ds[xdim].attrs.get("units", "").startswith("degree")
            others = [d for d in u.dims if d not in (tdim, xdim, ydim)]
            sel = {d: min(self.depth_index, ds.sizes[d] - 1) for d in others}
            ua = u.isel(sel).transpose(tdim, ydim, xdim)
            va = v.isel(sel).transpose(tdim, ydim, xdim)
            times = ds[tdim].values
            xs = np.asarray(ds[xdim].values, dtype=float)
            ys = np.asarray(ds[ydim].values, dtype=float)
            for arr, name in ((xs, xdim), (ys, ydim)):
                if arr.size < 2 or not np.all(np.diff(arr) > 0):
                    raise ConfigError("path", message=f"coordinate {name!r} of {path} is not increasing")
            t_sec = self._seconds(times, path)
            if t_sec.size < 1 or (t_sec.size > 1 and not np.all(np.diff(t_sec) > 0)):
                raise ConfigError("path", message=f"the time axis {tdim!r} of {path} is not increasing")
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
                raise ConfigError("centre", list(self.centre), f"a box of {size:g} m that the file's grid covers "
                                  f"({'lon' if geographic else 'x'} {xs[0]:g}..{xs[-1]:g}, {'lat' if geographic else 'y'} {ys[0]:g}..{ys[-1]:g})")
            t0 = self._start_seconds(times, t_sec, path)
            t_end = t0 + self.steps * self.seconds_per_step
            if t0 < t_sec[0] - 1e-6 or t_end > t_sec[-1] + 1e-6:
                raise ConfigError("start", self.start, f"a time whose {self.steps} steps of {self.seconds_per_step:g} s "
                                  f"lie within the file's time axis ({times[0]} to {times[-1]})")
            # the part of the grid the mission needs (one cell of margin), over the mission's time span
            ix = slice(max(int(np.searchsorted(gx, lo)) - 2, 0), min(int(np.searchsorted(gx, hi)) + 2, gx.size))
            iy = slice(max(int(np.searchsorted(gy, lo)) - 2, 0), min(int(np.searchsorted(gy, hi)) + 2, gy.size))
            k0 = max(int(np.searchsorted(t_sec, t0, side="right")) - 1, 0)
            k1 = min(int(np.searchsorted(t_sec, t_end, side="left")) + 1, t_sec.size)
            U = np.asarray(ua.isel({tdim: slice(k0, k1), ydim: iy, xdim: ix}).values, dtype=float) * factor[0]
            V = np.asarray(va.isel({tdim: slice(k0, k1), ydim: iy, xdim: ix}).values, dtype=float) * factor[1]
        finally:
            ds.close()
        masked = ~(np.isfinite(U) & np.isfinite(V))
        cells = masked.any(axis=0)  # land, or missing at some time of the mission
        if cells.any():
            log.warning("%s: %d of the %d grid cells around the mission's box are land or missing; their velocity counts as 0",
                        path.name, int(cells.sum()), cells.size)
        U = np.where(masked, 0.0, U)
        V = np.where(masked, 0.0, V)
        to_field = self.seconds_per_step / scale  # m/s -> field metres per step
        return dict(gx=gx[ix], gy=gy[iy], t=t_sec[k0:k1] - t0, U=U * to_field, V=V * to_field, masked=int(cells.sum()))

    @staticmethod
    def _seconds(times: np.ndarray, path: Path) -> np.ndarray:
        if np.issubdtype(times.dtype, np.datetime64):
            return (times - times[0]).astype("timedelta64[ns]").astype(np.int64) / 1e9
        if np.issubdtype(times.dtype, np.number):
            return np.asarray(times, dtype=float) - float(times[0])  # undecoded: assume seconds
        raise ConfigError("path", message=f"the time axis of {path} is neither a datetime nor a number")

    def _start_seconds(self, times: np.ndarray, t_sec: np.ndarray, path: Path) -> float:
        if self.start is None:
            return 0.0
        if not np.issubdtype(times.dtype, np.datetime64):
            raise ConfigError("start", self.start, f"null: the time axis of {path} has no dates")
        try:
            t = np.datetime64(self.start, "ns")
        except ValueError:
            raise ConfigError("start", self.start, "an ISO time such as 2026-06-01T12:00") from None
        return float((t - times[0]).astype("timedelta64[ns]").astype(np.int64)) / 1e9

    # ------------------------------------------------------------------------------------------
    @property
    def masked_cells(self) -> int:
        return self._data["masked"]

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
            f0 = _bilinear_rect(F[k], d["gx"], d["gy"], xy)
            out[:, c] = f0 if a == 0.0 or ts.size == 1 else (1 - a) * f0 + a * _bilinear_rect(F[k + 1], d["gx"], d["gy"], xy)
        return out


def _bilinear_rect(F: np.ndarray, gx: np.ndarray, gy: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of F (ny, nx) on the rectangular grid gx (nx,), gy (ny,), clamped."""
    x = np.clip(xy[:, 0], gx[0], gx[-1])
    y = np.clip(xy[:, 1], gy[0], gy[-1])
    i = np.clip(np.searchsorted(gx, x, side="right") - 1, 0, gx.size - 2)
    j = np.clip(np.searchsorted(gy, y, side="right") - 1, 0, gy.size - 2)
    fx = (x - gx[i]) / (gx[i + 1] - gx[i])
    fy = (y - gy[j]) / (gy[j + 1] - gy[j])
    return ((1 - fx) * (1 - fy) * F[j, i] + fx * (1 - fy) * F[j, i + 1] + (1 - fx) * fy * F[j + 1, i]
            + fx * fy * F[j + 1, i + 1])
