"""The operator's own map under the field (``--basemap FILE``): a georeferenced image read
offline and reprojected into the view's local metres.

A GeoTIFF (an orthophoto from OpenDroneMap or farm software) is read with tifffile, its
placement from the GeoTIFF tags (ModelPixelScale + ModelTiepoint, or ModelTransformation) and
its coordinate system from the GeoKeys (an EPSG code). A PNG or JPEG takes a world file
beside it (``.pgw``/``.jgw``/``.pngw``/``.jpgw``/``.wld``) and a ``.prj`` for its system;
without a ``.prj`` its coordinates are read as WGS84 longitude/latitude when they can be.
:func:`place` warps the image onto a north-up grid of the local frame (pymap3d, and pyproj
for a projected system such as UTM), so the page and ``plan.png`` draw it as they draw the
field: at ``east_min_m, north_max_m``, ``width_m`` by ``height_m``. Nothing is fetched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pymap3d

from uav_soil.errors import ConfigError
from uav_soil.frames import GeoPoint, LocalFrame

__all__ = ["Basemap", "PlacedBasemap", "frame_of_home_event", "load_basemap", "place"]

MAX_PX = 2048
"""Largest side of the warped image (the page scales it; more only costs memory)."""
_WGS84 = "EPSG:4326"
_USER_DEFINED = 32767
_WORLD_EXT = {".png": (".pgw", ".pngw", ".wld"), ".jpg": (".jgw", ".jpgw", ".wld"),
              ".jpeg": (".jgw", ".jpegw", ".jpgw", ".wld")}


@dataclass(frozen=True, kw_only=True)
class Basemap:
    """A georeferenced image as read."""

    path: str
    """The file."""
    image_bgra: np.ndarray
    """Its pixels, BGRA uint8 (alpha 255 unless the file had its own)."""
    affine: tuple[float, float, float, float, float, float]
    """``(a, b, c, d, e, f)``: the outer corner of pixel (col, row) is at
    ``x = a col + b row + c``, ``y = d col + e row + f`` in :attr:`crs`."""
    crs: str
    """``EPSG:NNNN`` or a WKT string; ``EPSG:4326`` has x longitude, y latitude."""

    def __post_init__(self) -> None:
        a, b, _, d, e, _ = self.affine
        if not all(math.isfinite(v) for v in self.affine) or abs(a * e - b * d) < 1e-30:
            raise ConfigError(f"--basemap {self.path}: its placement is degenerate "
                              f"{self.affine}")


@dataclass(frozen=True, kw_only=True)
class PlacedBasemap:
    """A basemap warped onto the local frame, north up."""

    png: bytes
    """The warped image (transparent outside the original)."""
    east_min_m: float
    """West edge, metres east of home."""
    north_max_m: float
    """North edge, metres north of home."""
    width_m: float
    """East-west size, metres."""
    height_m: float
    """North-south size, metres."""
    image_bgra: np.ndarray
    """The warped pixels (for plan.png)."""

    def extent(self, url: str = "/api/basemap.png") -> dict[str, Any]:
        """What the page draws it by (the same keys as the soil map's)."""
        return {"url": url, "east_min_m": self.east_min_m, "north_max_m": self.north_max_m,
                "width_m": self.width_m, "height_m": self.height_m}


def load_basemap(path: str | Path) -> Basemap:
    """Read a GeoTIFF, or a PNG/JPEG with a world file; ConfigError says what is missing."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"--basemap {p}: no such file")
    suffix = p.suffix.lower()
    if suffix in (".tif", ".tiff"):
        return _geotiff(p)
    if suffix in _WORLD_EXT:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ConfigError(f"--basemap {p}: not a readable {suffix[1:].upper()} image")
        return Basemap(path=str(p), image_bgra=_bgra(img), affine=_world_file(p),
                       crs=_prj(p))
    raise ConfigError(f"--basemap {p}: use a GeoTIFF (.tif) or a PNG/JPEG with a world file")


def _bgra(img: np.ndarray) -> np.ndarray:
    img = np.asarray(img)
    if img.dtype != np.uint8:  # 16-bit or float orthophotos: stretched to 8 bits
        f = img.astype(np.float64)
        lo, hi = np.nanpercentile(f, 0.5), np.nanpercentile(f, 99.5)
        img = np.clip((f - lo) / max(hi - lo, 1e-12) * 255.0, 0, 255).astype(np.uint8)
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGRA)
    if img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2BGRA)
    return np.ascontiguousarray(img[:, :, :4])


def _geotiff(p: Path) -> Basemap:
    import tifffile

    try:
        with tifffile.TiffFile(p) as tif:
            page = tif.pages.first
            tags = page.geotiff_tags
            data = page.asarray()
    except Exception as exc:  # tifffile raises its own and numpy's errors
        raise ConfigError(f"--basemap {p}: not a readable TIFF: {exc}") from exc
    if not tags:
        raise ConfigError(f"--basemap {p}: a TIFF without GeoTIFF tags (no placement)")
    if data.ndim == 3 and data.shape[0] in (3, 4) and data.shape[2] not in (3, 4):
        data = np.moveaxis(data, 0, -1)  # planar configuration
    if data.ndim == 3 and data.shape[2] >= 3:
        rgb = data[:, :, :4] if data.shape[2] >= 4 else data[:, :, :3]
        data = rgb[:, :, [2, 1, 0, 3][: rgb.shape[2]]]  # RGB(A) → BGR(A)
    if "ModelTransformation" in tags:
        m = np.asarray(tags["ModelTransformation"], float).reshape(4, 4)
        affine = (m[0, 0], m[0, 1], m[0, 3], m[1, 0], m[1, 1], m[1, 3])
    elif "ModelPixelScale" in tags and "ModelTiepoint" in tags:
        sx, sy = (float(v) for v in list(tags["ModelPixelScale"])[:2])
        i, j, _, x, y, _ = (float(v) for v in list(tags["ModelTiepoint"])[:6])
        affine = (sx, 0.0, x - i * sx, 0.0, -sy, y + j * sy)
    else:
        raise ConfigError(f"--basemap {p}: no ModelPixelScale/ModelTiepoint or "
                          "ModelTransformation tag (no placement)")
    if int(tags.get("GTRasterTypeGeoKey", 1)) == 2:  # PixelIsPoint: the tie is a centre
        a, b, c, d, e, f = affine
        affine = (a, b, c - (a + b) / 2, d, e, f - (d + e) / 2)
    return Basemap(path=str(p), image_bgra=_bgra(data), affine=affine, crs=_geokeys_crs(p, tags))


def _geokeys_crs(p: Path, tags: dict[str, Any]) -> str:
    model = int(tags.get("GTModelTypeGeoKey", 0))
    key = "ProjectedCSTypeGeoKey" if model == 1 else "GeographicTypeGeoKey"
    code = tags.get(key)
    if code is None and model == 0:
        code = tags.get("ProjectedCSTypeGeoKey") or tags.get("GeographicTypeGeoKey")
    if code is None or int(code) == _USER_DEFINED:
        raise ConfigError(f"--basemap {p}: its coordinate system is not given by an EPSG "
                          "code (GeoKeys); export it with one (EPSG:4326 or the field's UTM "
                          "zone)")
    return f"EPSG:{int(code)}"


def _world_file(p: Path) -> tuple[float, float, float, float, float, float]:
    for ext in _WORLD_EXT[p.suffix.lower()]:
        for cand in (p.with_suffix(ext), p.with_suffix(ext.upper())):
            if cand.is_file():
                try:
                    a, d, b, e, c, f = (float(x) for x in cand.read_text().split()[:6])
                except ValueError as exc:
                    raise ConfigError(f"--basemap {cand}: a world file has six numbers, "
                                      "one a line") from exc
                # a world file names the centre of the upper-left pixel; the affine its corner
                return a, b, c - (a + b) / 2, d, e, f - (d + e) / 2
    raise ConfigError(f"--basemap {p}: no world file beside it "
                      f"({', '.join(p.with_suffix(x).name for x in _WORLD_EXT[p.suffix.lower()])})")


def _prj(p: Path) -> str:
    prj = p.with_suffix(".prj")
    return prj.read_text(encoding="utf-8", errors="replace").strip() if prj.is_file() \
        else _WGS84


def _to_crs(crs: str, lat: np.ndarray, lon: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if crs == _WGS84:
        return lon, lat
    try:
        from pyproj import CRS, Transformer
        from pyproj.exceptions import CRSError
    except ImportError as exc:  # pragma: no cover - pyproj is a dependency
        raise ConfigError(f"a basemap in {crs[:40]} needs pyproj") from exc
    try:
        tr = Transformer.from_crs(CRS.from_epsg(4326), CRS.from_user_input(crs),
                                  always_xy=True)
    except CRSError as exc:
        raise ConfigError(f"--basemap: unknown coordinate system {crs[:60]!r}: {exc}") from exc
    x, y = tr.transform(lon, lat)
    return np.asarray(x), np.asarray(y)


def _from_crs(crs: str, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lat, lon) of CRS coordinates."""
    if crs == _WGS84:
        return y, x
    from pyproj import CRS, Transformer

    tr = Transformer.from_crs(CRS.from_user_input(crs), CRS.from_epsg(4326), always_xy=True)
    lon, lat = tr.transform(x, y)
    return np.asarray(lat), np.asarray(lon)


def frame_of_home_event(rec: dict[str, Any]) -> LocalFrame:
    """The frame a run's positions are in, from its ``home`` event: the field frame the agent
    reports with it (``frame``: its origin at ``[area] home``), or in a run recorded before
    the field frame existed, the vehicle's home itself. Raises on a malformed event."""
    frame = rec.get("frame")
    o: dict[str, Any] = frame if isinstance(frame, dict) else rec
    return LocalFrame(GeoPoint(float(o["lat_deg"]), float(o["lon_deg"]), float(o["alt_m"])))


def place(bm: Basemap, frame: LocalFrame, *, max_px: int = MAX_PX) -> PlacedBasemap:
    """``bm`` warped onto a north-up grid of ``frame``'s metres (east right), transparent
    outside the original; ConfigError when it is not near the frame (over 50 km away)."""
    h, w = bm.image_bgra.shape[:2]
    a, b, c, d, e, f = bm.affine
    # the outline, densely sampled (a projected image is not a rectangle in local metres)
    t = np.linspace(0.0, 1.0, 33)
    cols = np.concatenate([t * w, np.full_like(t, w), (1 - t) * w, np.zeros_like(t)])
    rows = np.concatenate([np.zeros_like(t), t * h, np.full_like(t, h), (1 - t) * h])
    lat, lon = _from_crs(bm.crs, a * cols + b * rows + c, d * cols + e * rows + f)
    home = frame.home
    n, e_, _ = pymap3d.geodetic2ned(lat, lon, np.full_like(lat, home.alt_m), home.lat_deg,
                                    home.lon_deg, home.alt_m)
    if not (np.all(np.isfinite(n)) and np.all(np.isfinite(e_))) or \
            float(np.min(np.hypot(n, e_))) > 50_000.0:
        raise ConfigError(f"--basemap {bm.path}: it lies over 50 km from home "
                          f"({home.lat_deg:.6f}, {home.lon_deg:.6f}): wrong file or "
                          "coordinate system?")
    n0, n1, e0, e1 = float(n.min()), float(n.max()), float(e_.min()), float(e_.max())
    # about the source's own resolution, bounded
    src_res = max(n1 - n0, e1 - e0) / max(h, w)
    res = max(src_res, max(n1 - n0, e1 - e0) / max_px, 1e-3)
    ow, oh = max(1, math.ceil((e1 - e0) / res)), max(1, math.ceil((n1 - n0) / res))
    # the mapping is smooth: computed every 8th pixel (grid point k is pixel k * 8),
    # interpolated to every pixel
    step = 8
    gx = np.arange(0, ow + step, step, dtype=float)
    gy = np.arange(0, oh + step, step, dtype=float)
    ge, gn = np.meshgrid(e0 + (gx + 0.5) * res, n1 - (gy + 0.5) * res)
    glat, glon, _ = pymap3d.ned2geodetic(gn, ge, np.zeros_like(gn), home.lat_deg,
                                         home.lon_deg, home.alt_m)
    x, y = _to_crs(bm.crs, np.asarray(glat), np.asarray(glon))
    det = a * e - b * d
    dx, dy = x - c, y - f
    col = (e * dx - b * dy) / det - 0.5  # pixel centres for cv2.remap
    row = (-d * dx + a * dy) / det - 0.5
    map_x, map_y = _align(col, ow, oh, step), _align(row, ow, oh, step)
    out = cv2.remap(bm.image_bgra, map_x, map_y, cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
    ok, buf = cv2.imencode(".png", out)
    if not ok:
        raise ConfigError(f"--basemap {bm.path}: cannot encode the warped image")
    return PlacedBasemap(png=bytes(buf.tobytes()), east_min_m=e0, north_max_m=n1,
                         width_m=ow * res, height_m=oh * res, image_bgra=out)


def _align(coarse: np.ndarray, ow: int, oh: int, step: int) -> np.ndarray:
    """Bilinear interpolation of a grid sampled every ``step`` pixels onto every pixel."""
    gy, gx = coarse.shape
    fx = np.arange(ow, dtype=np.float64) / step
    fy = np.arange(oh, dtype=np.float64) / step
    x0 = np.minimum(fx.astype(int), gx - 2)
    y0 = np.minimum(fy.astype(int), gy - 2)
    tx, ty = (fx - x0)[None, :], (fy - y0)[:, None]
    c00 = coarse[np.ix_(y0, x0)]
    c01 = coarse[np.ix_(y0, x0 + 1)]
    c10 = coarse[np.ix_(y0 + 1, x0)]
    c11 = coarse[np.ix_(y0 + 1, x0 + 1)]
    top = c00 * (1 - tx) + c01 * tx
    bot = c10 * (1 - tx) + c11 * tx
    return np.asarray(top * (1 - ty) + bot * ty, np.float32)
