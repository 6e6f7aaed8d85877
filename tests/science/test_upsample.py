"""The fast map generator's compiled last stage: OpenCV's bicubic and numpy's quantile, exactly."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from uav_soil.world import MapConfig, generate_map
from uav_soil.world._upsample import CubicThreshold, quantile32


@pytest.fixture
def opencv_generic() -> Iterator[None]:
    """OpenCV with its Intel IPP path off: its own bicubic code, the one reproduced."""
    was = cv2.ipp.useIPP()
    cv2.ipp.setUseIPP(False)
    try:
        yield
    finally:
        cv2.ipp.setUseIPP(was)


def _field(rng: np.random.Generator, side: int) -> np.ndarray:
    return cv2.GaussianBlur(rng.random((side, side), dtype=np.float32), (0, 0), 3)


@pytest.mark.parametrize(("src", "factor", "size"), [
    (200, 5, 1000),  # the paper's maps (the compiled pass)
    (40, 5, 197),    # a map side that is not a multiple of 5 (cropped)
    (12, 5, 60),     # small: the compiled pass's edges are most of it
    (32, 3, 96),     # another factor (the numpy path)
])  # upsampled widths that OpenCV's vector loop covers whole (its scalar tail sums in
#     another order): the paper's 1000 px is one
def test_cubic_threshold_is_opencvs_bicubic_then_compare(opencv_generic: None, src: int,
                                                         factor: int, size: int) -> None:
    rng = np.random.default_rng(src)
    up = CubicThreshold(src_px=src, factor=factor, size_px=size, compiled=True)
    plain = CubicThreshold(src_px=src, factor=factor, size_px=size, compiled=False)
    for _ in range(6):
        low = _field(rng, src)
        level = float(np.quantile(low, rng.uniform(0.3, 0.97)))
        full = cv2.resize(low, (src * factor, src * factor), interpolation=cv2.INTER_CUBIC)
        want = cv2.compare(full, level, cv2.CMP_GT)[:size, :size]  # type: ignore[call-overload]
        got = up.mask(low, level)
        assert got.dtype == np.uint8 and got.shape == (size, size)
        assert np.array_equal(got, want), f"{int((got != want).sum())} pixels differ"
        assert np.array_equal(plain.mask(low, level), want)
        for r, c in rng.integers(0, size, size=(20, 2)):
            assert up.value(low, int(r), int(c)) == full[r, c], (r, c)


def test_the_numpy_path_is_the_compiled_one() -> None:
    rng = np.random.default_rng(5)
    compiled = CubicThreshold(src_px=200, factor=5, size_px=1000, compiled=True)
    plain = CubicThreshold(src_px=200, factor=5, size_px=1000, compiled=False)
    assert compiled._compilable
    for _ in range(3):
        low = _field(rng, 200)
        level = float(np.quantile(low, 0.8))
        assert np.array_equal(compiled.mask(low, level), plain.mask(low, level))


def test_quantile32_is_numpys_to_the_bit() -> None:
    rng = np.random.default_rng(11)
    for i in range(400):
        n = int(rng.integers(2, 3000))
        values = rng.random(n, dtype=np.float32)
        if i % 4 == 0:  # ties
            values = np.round(values * 7).astype(np.float32)
        if i % 4 == 1:  # the maps' case: a smooth field
            values = _field(rng, 60).ravel()
        for q in (rng.uniform(), 0.0, 1.0, 0.5, 0.95, 1 - 0.05 * rng.uniform()):
            assert quantile32(values, float(q)) == float(np.quantile(values, float(q))), (i, q)


def test_fast_maps_keep_the_centre_clear_and_their_abundance() -> None:
    cfg = MapConfig()
    for i in range(40):
        m = generate_map(np.random.default_rng([7, i]), config=cfg)
        assert m.mask[500, 500] == 0
        assert abs(m.abundance - m.target_abundance) < 0.005, (i, m.abundance)


def test_a_flight_draws_its_map_without_numba() -> None:
    """Flying and the demo draw one map: numba is not imported for it (its import and cache
    cost a flight more than the numpy pass's 16 ms), and the map is the same."""
    import subprocess
    import sys

    code = ("import sys, numpy as np\n"
            "from uav_soil.world import generate_map\n"
            "m = generate_map(np.random.default_rng(1))\n"
            "print('numba' in sys.modules, int(m.mask.sum()) // 255)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    here = generate_map(np.random.default_rng(1))
    assert out == ["False", str(int(here.mask.sum()) // 255)]


def test_the_compiled_pass_is_compiled_only_where_many_maps_are_drawn(tmp_path: Path) -> None:
    """With numba loaded (as in the agent) but the pass not in its cache, a map takes the
    numpy pass rather than a second of compiling; prefer_compiled() (the campaign's and
    the env's) compiles and caches it, and the maps are the same."""
    import os
    import subprocess
    import sys

    code = ("import numba, numpy as np, pathlib, sys\n"
            "from uav_soil.world import generate_map\n"
            "from uav_soil.world import _upsample\n"
            "a = generate_map(np.random.default_rng(4)).mask\n"
            "cached = lambda: len(list(pathlib.Path(sys.argv[1]).rglob('_upsample.*.nbi')))\n"
            "print(cached())\n"
            "_upsample.prefer_compiled()\n"
            "b = generate_map(np.random.default_rng(4)).mask\n"
            "print(cached(), bool((a == b).all()))\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True,
                         text=True, timeout=240, check=True, env=env).stdout.split()
    assert out == ["0", "2", "True"]
