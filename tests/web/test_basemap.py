"""The operator's basemap: a GeoTIFF (UTM, WGS84) or a PNG with a world file, read offline
and placed in the local frame by lat/lon; what it cannot place, it says."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.web.geotiff import MARK_RGB, write_orthophoto
from uav_soil.errors import ConfigError
from uav_soil.field.basemap import PlacedBasemap, load_basemap, place
from uav_soil.frames import GeoPoint, LocalFrame

REPO = Path(__file__).resolve().parents[2]
HOME = GeoPoint(47.397742, 8.545594, 488.0)
FRAME = LocalFrame(HOME)
MARK_BGR = MARK_RGB[::-1]


def _at(pl: PlacedBasemap, north_m: float, east_m: float) -> tuple[int, ...]:
    h, w = pl.image_bgra.shape[:2]
    col = int((east_m - pl.east_min_m) / pl.width_m * w)
    row = int((pl.north_max_m - north_m) / pl.height_m * h)
    return tuple(int(v) for v in pl.image_bgra[row, col])


def _mark_ne(north_m: float, east_m: float) -> tuple[float, float]:
    g = FRAME.to_geodetic(north_m, east_m)
    return g.lat_deg, g.lon_deg


def test_a_utm_geotiff_lands_where_its_lat_lon_says(tmp_path: Path) -> None:
    tif = tmp_path / "ortho.tif"
    c = FRAME.to_geodetic(20.0, -10.0)
    epsg = write_orthophoto(tif, center=(c.lat_deg, c.lon_deg), size_m=300.0,
                            mark=_mark_ne(60.0, 45.0), rng=np.random.default_rng(2))
    bm = load_basemap(tif)
    assert bm.crs == f"EPSG:{epsg}" == "EPSG:32632"
    pl = place(bm, FRAME)
    assert _at(pl, 60.0, 45.0) == (*MARK_BGR, 255)
    assert _at(pl, 60.0, 45.0 + 8.0)[:3] != MARK_BGR  # 8 m away: the field, not the mark
    assert _at(pl, 75.0, 45.0)[:3] != MARK_BGR
    # the extent is the image's 300 m (a UTM grid is turned ~1.5 degrees from true north here)
    assert 300.0 <= pl.width_m <= 320.0 and 300.0 <= pl.height_m <= 320.0
    assert _at(pl, pl.north_max_m - 0.1, pl.east_min_m + 0.1)[3] == 0  # outside: clear


def test_a_wgs84_geotiff_and_a_png_with_a_world_file(tmp_path: Path) -> None:
    import tifffile

    # 0.00001 deg pixels; the mark 40 px right, 30 px down of the corner
    lat0, lon0 = FRAME.to_geodetic(50.0, -50.0).lat_deg, FRAME.to_geodetic(50.0, -50.0).lon_deg
    img = np.full((120, 160, 3), (30, 140, 60), np.uint8)
    img[26:35, 36:45] = MARK_RGB
    mark = GeoPoint(lat0 - 30.5e-5 * 1.0, lon0 + 40.5e-5, HOME.alt_m)
    mn, me, _ = FRAME.to_ned(mark)
    tifffile.imwrite(tmp_path / "wgs.tif", img, photometric="rgb", extratags=[
        (33550, 12, 3, (1e-5, 1e-5, 0.0), True),
        (33922, 12, 6, (0.0, 0.0, 0.0, lon0, lat0, 0.0), True),
        (34735, 3, 16, (1, 1, 0, 3, 1024, 0, 1, 2, 1025, 0, 1, 1, 2048, 0, 1, 4326), True)])
    pl = place(load_basemap(tmp_path / "wgs.tif"), FRAME)
    assert _at(pl, mn, me) == (*MARK_BGR, 255)
    # the same picture as a PNG: the world file names the centre of the upper-left pixel
    cv2.imwrite(str(tmp_path / "ortho.png"), img[:, :, ::-1])
    (tmp_path / "ortho.pgw").write_text(
        f"1e-5\n0\n0\n-1e-5\n{lon0 + 0.5e-5!r}\n{lat0 - 0.5e-5!r}\n")
    pl2 = place(load_basemap(tmp_path / "ortho.png"), FRAME)
    assert _at(pl2, mn, me) == (*MARK_BGR, 255)
    assert abs(pl2.east_min_m - pl.east_min_m) < 0.01
    assert abs(pl2.north_max_m - pl.north_max_m) < 0.01


def test_a_png_in_utm_takes_its_prj(tmp_path: Path) -> None:
    from pyproj import CRS, Transformer

    tr = Transformer.from_crs(4326, 32632, always_xy=True)
    g = FRAME.to_geodetic(0.0, 0.0)
    x0, y0 = tr.transform(g.lon_deg, g.lat_deg)
    img = np.full((100, 100, 3), 90, np.uint8)
    img[50:54, 50:54] = MARK_BGR
    cv2.imwrite(str(tmp_path / "o.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 100])
    (tmp_path / "o.jgw").write_text(f"1\n0\n0\n-1\n{x0 + 0.5}\n{y0 - 0.5}\n")
    (tmp_path / "o.prj").write_text(CRS.from_epsg(32632).to_wkt())
    pl = place(load_basemap(tmp_path / "o.jpg"), FRAME)
    lon, lat = Transformer.from_crs(32632, 4326, always_xy=True).transform(x0 + 52, y0 - 52)
    n, e, _ = FRAME.to_ned(GeoPoint(lat, lon, HOME.alt_m))
    b, gr, r, a = _at(pl, n, e)
    assert r > 200 and b > 200 and gr < 60 and a == 255  # the mark (JPEG: near its colour)


def test_what_cannot_be_placed_is_one_clear_error(tmp_path: Path) -> None:
    import tifffile

    with pytest.raises(ConfigError, match="no such file"):
        load_basemap(tmp_path / "none.tif")
    tifffile.imwrite(tmp_path / "plain.tif", np.zeros((8, 8), np.uint8))
    with pytest.raises(ConfigError, match="without GeoTIFF tags"):
        load_basemap(tmp_path / "plain.tif")
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((8, 8), np.uint8))
    with pytest.raises(ConfigError, match="no world file"):
        load_basemap(tmp_path / "a.png")
    (tmp_path / "a.pgw").write_text("1\n0\nnot a number\n")
    with pytest.raises(ConfigError, match="six numbers"):
        load_basemap(tmp_path / "a.png")
    (tmp_path / "a.bmp").write_bytes(b"BM")
    with pytest.raises(ConfigError, match="GeoTIFF"):
        load_basemap(tmp_path / "a.bmp")
    far = tmp_path / "far.tif"
    write_orthophoto(far, center=(48.5, 9.5), size_m=100.0, mark=(48.5, 9.5),
                     rng=np.random.default_rng(0))
    with pytest.raises(ConfigError, match="over 50 km from home"):
        place(load_basemap(far), FRAME)
    r = subprocess.run([sys.executable, "-m", "uav_soil.cli", "fly", "--sim", "--basemap",
                        str(far)], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2 and "--web" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "uav_soil.cli", "fly", "--sim", "--web", "0",
                        "--basemap", str(tmp_path / "plain.tif")], capture_output=True,
                       text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2 and "GeoTIFF tags" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "uav_soil.cli", "fly", "--sim", "--web", "0",
                        "--basemap", str(far), "--out", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=60, cwd=REPO)
    assert r.returncode == 2 and "over 50 km" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "run").exists()  # refused before anything flew


def test_plan_png_is_drawn_over_the_basemap(tmp_path: Path) -> None:
    tif = tmp_path / "ortho.tif"
    c = FRAME.to_geodetic(10.0, 0.0)
    write_orthophoto(tif, center=(c.lat_deg, c.lon_deg), size_m=500.0, mark_m=20.0,
                     mark=_mark_ne(120.0, 150.0), rng=np.random.default_rng(3))

    def plan(*extra: str) -> np.ndarray:
        out = tmp_path / ("with" if extra else "without")
        r = subprocess.run([sys.executable, "-m", "uav_soil.cli", "plan", "grid-sampling",
                            "--out", str(out), *extra], capture_output=True, text=True,
                           timeout=120, cwd=REPO)
        assert r.returncode == 0, r.stderr
        return np.asarray(cv2.imread(str(out / "plan.png")))

    def marked(img: np.ndarray) -> int:
        b, g, r = (img[..., k].astype(int) for k in range(3))
        return int(np.count_nonzero((r > 220) & (b > 220) & (g < 40)))

    assert marked(plan()) == 0
    assert marked(plan("--basemap", str(tif))) > 20
