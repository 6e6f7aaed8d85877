"""Imported by the campaign's fork server: compiles (or loads from numba's cache) the fast
episode loop once, so that every worker forked from the server starts warm."""

from __future__ import annotations

import cv2

# No OpenCV thread pool in the server: a child forked from a process whose pool ran can
# deadlock in its first cv2 call. The workers run single-threaded anyway.
cv2.setNumThreads(0)

from uav_soil.campaign._compile import warm_up  # noqa: E402

warm_up()
