"""The packed and binary files a field boundary comes in: KMZ (zipped KML) and ESRI Shapefile.

Both are unpacked to what :mod:`uav_soil.field.boundary` reads as text: a KMZ's KML bytes, a
shapefile's shapes as GeoJSON features in WGS84 (pyshp, no GDAL; pyproj for a ``.prj`` of
another system). Every failure is one :class:`ConfigError` naming the file.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from struct import error as struct_error
from typing import Any

from uav_soil.errors import ConfigError

__all__ = ["MAX_FILE_BYTES", "kml_of_kmz", "shapefile_features"]

MAX_FILE_BYTES = 20_000_000
"""Largest boundary file read (and largest KML a KMZ may unpack to)."""


def kml_of_kmz(raw: bytes, path: str) -> bytes:
    """The KML inside a KMZ: ``doc.kml`` at the top, else the first ``.kml`` member."""
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as z:
            kmls = [i for i in z.infolist() if i.filename.lower().endswith(".kml")]
            if not kmls:
                raise ConfigError(f"{path}: this KMZ holds no .kml file")
            info = next((i for i in kmls if i.filename.lower() == "doc.kml"), kmls[0])
            if info.file_size > MAX_FILE_BYTES:
                raise ConfigError(f"{path}: {info.filename} unpacks to {info.file_size} bytes; "
                                  f"at most {MAX_FILE_BYTES}")
            with z.open(info) as f:
                data = f.read(MAX_FILE_BYTES + 1)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError,
            NotImplementedError) as exc:
        raise ConfigError(f"{path}: not a readable KMZ (zip) archive: {exc}") from exc
    if len(data) > MAX_FILE_BYTES:
        raise ConfigError(f"{path}: its KML unpacks to more than {MAX_FILE_BYTES} bytes")
    return data


def shapefile_features(p: Path) -> dict[str, Any]:
    """An ESRI Shapefile's shapes (pyshp) as a GeoJSON FeatureCollection, each named by a
    ``name`` attribute when it has one, converted to WGS84 from the system its ``.prj``
    gives."""
    import shapefile  # pyshp

    path = str(p)
    try:
        if p.stat().st_size > MAX_FILE_BYTES:
            raise ConfigError(f"{path}: a boundary file may have at most {MAX_FILE_BYTES} bytes")
        with shapefile.Reader(path) as rd:
            fields = [f[0] for f in rd.fields[1:]]
            name_key = next((f for f in fields if f.lower() in ("name", "label", "id")), None)
            items = []
            for i, sr in enumerate(rd.iterShapeRecords()):
                geo = sr.shape.__geo_interface__
                name = str(sr.record[name_key]) if name_key else ""
                items.append({"type": "Feature", "geometry": geo,
                              "properties": {"name": name or f"shape {i + 1}"}})
    except ConfigError:
        raise
    except (OSError, shapefile.ShapefileException, ValueError, IndexError, struct_error) as exc:
        raise ConfigError(f"{path}: not a readable ESRI Shapefile: {exc}") from exc
    prj = p.with_suffix(".prj")
    if prj.is_file():
        items = _to_wgs84(items, prj)
    if not items:
        raise ConfigError(f"{path}: the shapefile holds no shape")
    return {"type": "FeatureCollection", "features": items}


def _to_wgs84(items: list[dict[str, Any]], prj: Path) -> list[dict[str, Any]]:
    """Features in the system ``prj`` (WKT) names, converted to longitude/latitude."""
    from pyproj import CRS, Transformer
    from pyproj.exceptions import CRSError

    try:
        crs = CRS.from_wkt(prj.read_text("utf-8", errors="replace"))
    except (CRSError, OSError) as exc:
        raise ConfigError(f"{prj}: not a coordinate system pyproj reads: {exc}") from exc
    if crs.is_geographic and crs.equals(CRS.from_epsg(4326), ignore_axis_order=True):
        return items
    tr = Transformer.from_crs(crs, CRS.from_epsg(4326), always_xy=True)

    def conv(c: Any) -> Any:
        if c and isinstance(c[0], int | float):
            x, y = tr.transform(c[0], c[1])
            return [x, y]
        return [conv(v) for v in c]

    out = []
    for f in items:
        g = dict(f["geometry"])
        g["coordinates"] = conv(g.get("coordinates", []))
        out.append({**f, "geometry": g})
    return out
