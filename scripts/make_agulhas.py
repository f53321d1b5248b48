#!/usr/bin/env python
"""Write the GlobCurrent subset that `scenario=agulhas` reads: the daily files cropped to the
Agulhas Bank, every value, attribute and name as the originals have them.

    .venv/bin/python scripts/make_agulhas.py SOURCE_FOLDER [--out stmcts/data/agulhas]

SOURCE_FOLDER holds the daily GlobCurrent L4 files (``*-GLOBCURRENT-L4-CUReul_hs-*.nc``, 0.25°,
netCDF-3) of the Agulhas region. Each is cropped to its nodes in 17.5–24.5° E, 37.5–33.75° S (28 × 15:
the bank off Cape Agulhas, with the coast, and the Agulhas Current's edge) and written under the
same name, netCDF-3, float64 as in the original. NaN (land) stays NaN; the non-CF attributes
(``Unit`` where CF has ``units``) stay as they are. The folder's SOURCE.md gives the credit.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.io import netcdf_file

LON = (17.5, 24.5)  # [deg E], node centres at .125 + k/4
LAT = (-37.5, -33.75)  # [deg N]

CREDIT = """# GlobCurrent surface currents, Agulhas Bank (cropped)

The daily files of this folder are a crop of the GlobCurrent L4 product `CUReul_hs-ALT_SUM`
v02.0 (ESA GlobCurrent project, Data User Element): its 28 × 15 nodes in 17.5–24.5° E,
37.5–33.75° S, {first} to {last}, {n} days, 0.25°, values, names and attributes unchanged (land
is NaN; units are in an attribute named `Unit`). They were taken from the example data the
OceanParcels project publishes for its tutorials (repository `OceanParcels/parcels-data`, folder
`data/GlobCurrent_example_data`) and cropped by `scripts/make_agulhas.py`.

Cite: the GlobCurrent L4 product CUReul_hs-ALT_SUM v02.0, and M.-H. Rio, S. Mulet and N. Picot
(2014), "Beyond GOCE for the ocean circulation estimate: synergetic use of altimetry, gravimetry,
and in situ data provides new insight into geostrophic and Ekman currents", Geophysical Research
Letters 41.
"""


def crop(src: Path, dst: Path) -> str:
    """Write src cropped to LON × LAT as dst; return the file's date (from its name)."""
    with netcdf_file(src, "r", mmap=False) as f:
        lon, lat = f.variables["lon"].data.copy(), f.variables["lat"].data.copy()
        ix = np.flatnonzero((lon >= LON[0]) & (lon <= LON[1]))
        iy = np.flatnonzero((lat >= LAT[0]) & (lat <= LAT[1]))
        with netcdf_file(dst, "w", version=f.version_byte) as g:
            for name, size in sorted(f.dimensions.items(), key=lambda d: d[1] is not None):  # the unlimited one first
                g.createDimension(name, {"lon": ix.size, "lat": iy.size}.get(name, size))
            for name, var in f.variables.items():
                data = var.data
                if var.dimensions == ("lon",):
                    data = data[ix]
                elif var.dimensions == ("lat",):
                    data = data[iy]
                elif var.dimensions[-2:] == ("lat", "lon"):
                    data = data[..., iy, :][..., ix]
                out = g.createVariable(name, data.dtype, var.dimensions)
                out[:] = data
                for key, value in var._attributes.items():
                    setattr(out, key, value)
    return src.name[:8]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("source", type=Path)
    p.add_argument("--out", type=Path, default=Path("stmcts/data/agulhas"))
    a = p.parse_args()
    files = sorted(a.source.glob("*-GLOBCURRENT-L4-CUReul_hs-*.nc"))
    if not files:
        raise SystemExit(f"no GlobCurrent files (*-GLOBCURRENT-L4-CUReul_hs-*.nc) in {a.source}")
    a.out.mkdir(parents=True, exist_ok=True)
    dates = [crop(f, a.out / f.name) for f in files]
    iso = [f"{d[:4]}-{d[4:6]}-{d[6:]}" for d in dates]
    (a.out / "SOURCE.md").write_text(CREDIT.format(first=iso[0], last=iso[-1], n=len(files)))
    size = sum(f.stat().st_size for f in a.out.glob("*.nc"))
    print(f"{len(files)} files, {size / 1e6:.2f} MB, in {a.out}")


if __name__ == "__main__":
    main()
