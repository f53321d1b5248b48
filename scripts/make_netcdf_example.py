#!/usr/bin/env python
"""Write the offline NetCDF example: a truth and a forecast of the same ten hours of a coastal
current, as a high-resolution model would give them (CF conventions, lon/lat, hourly-ish output).

    .venv/bin/python scripts/make_netcdf_example.py [--out stmcts/data/netcdf_example]

The water is fictional, off a coast at (-70.70 E, 41.50 N): a tidal ellipse (M2, 12.42 h; 0.25
m/s along-shore, 0.10 m/s across) and a cyclonic eddy of 1.5 km radius and 0.15 m/s peak speed
that drifts with the tide; land fills the grid's north-west corner. The "forecast" is the kind
of error a real forecast issued days earlier makes: the tide 40 minutes late and 15% weak, the
eddy 600 m too far east and 25% weak. Their difference is coherent in space and time.

Grid: 500 m over ±5 km (21 × 21), every 30 minutes for 10 hours (21 times); float32, compressed.
The scenario `scenario=netcdf_example` places the 150 m field on the central 6 km with 500 s a
step, so the tide moves the hotspot about 3 field metres a step (the paper's current: 5).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

LON0, LAT0 = -70.70, 41.50
R = 6_371_000.0
M2 = 12.42 * 3600.0  # [s]


def field(t: np.ndarray, x: np.ndarray, y: np.ndarray, lag: float, tide_gain: float, eddy_dx: float,
          eddy_gain: float) -> tuple[np.ndarray, np.ndarray]:
    """u, v [m/s] at times t (T,) [s] on the local grid x (nx,), y (ny,) [m]: shapes (T, ny, nx)."""
    w = 2 * np.pi / M2
    ph = w * (t - lag)
    ut = tide_gain * 0.25 * np.cos(ph)  # (T,)
    vt = tide_gain * 0.10 * np.sin(ph)
    # the eddy's centre drifts with the true tide's displacement
    ex = eddy_dx + 0.25 / w * np.sin(w * t)
    ey = -0.10 / w * (np.cos(w * t) - 1.0)
    X, Y = np.meshgrid(x, y)
    dx = X[None] - ex[:, None, None]
    dy = Y[None] - ey[:, None, None]
    r2 = dx * dx + dy * dy
    L = 1500.0
    g = eddy_gain * 0.15 * np.sqrt(np.e) / L * np.exp(-0.5 * r2 / L**2)  # peak 0.15 m/s at r = L
    u = ut[:, None, None] - g * dy
    v = vt[:, None, None] + g * dx
    return u, v


def write(path: Path, lag: float, tide_gain: float, eddy_dx: float, eddy_gain: float, title: str) -> None:
    import xarray as xr

    x = np.arange(-5000.0, 5001.0, 500.0)
    y = np.arange(-5000.0, 5001.0, 500.0)
    lon = LON0 + np.degrees(x / (R * np.cos(np.radians(LAT0))))
    lat = LAT0 + np.degrees(y / R)
    t = np.arange(0, 10 * 3600 + 1, 1800.0)
    u, v = field(t, x, y, lag, tide_gain, eddy_dx, eddy_gain)
    land = (x[None, :] < -3500.0) & (y[:, None] > 3000.0)
    u[:, land] = np.nan
    v[:, land] = np.nan
    times = np.datetime64("2026-06-01T00:00:00", "ns") + (t * 1e9).astype("timedelta64[ns]")
    enc = dict(zlib=True, complevel=6, dtype="float32", _FillValue=np.float32(-9999.0))
    ds = xr.Dataset(
        {
            "uo": (("time", "latitude", "longitude"), u.astype(np.float32),
                   dict(units="m s-1", standard_name="eastward_sea_water_velocity", long_name="eastward velocity")),
            "vo": (("time", "latitude", "longitude"), v.astype(np.float32),
                   dict(units="m s-1", standard_name="northward_sea_water_velocity", long_name="northward velocity")),
        },
        coords=dict(time=("time", times), latitude=("latitude", lat, dict(units="degrees_north", axis="Y")),
                    longitude=("longitude", lon, dict(units="degrees_east", axis="X"))),
        attrs=dict(title=title, Conventions="CF-1.8", source="stmcts scripts/make_netcdf_example.py (synthetic)"),
    )
    ds.to_netcdf(path, engine="h5netcdf", encoding={"uo": enc, "vo": enc})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "stmcts" / "data" / "netcdf_example")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    write(args.out / "truth.nc", 0.0, 1.0, 0.0, 1.0, "nowcast (the truth)")
    write(args.out / "forecast.nc", 40 * 60.0, 0.85, 600.0, 0.75, "forecast issued days earlier")
    for f in ("truth.nc", "forecast.nc"):
        print(f"wrote {args.out / f} ({(args.out / f).stat().st_size / 1024:.0f} KB)")


if __name__ == "__main__":
    main()
