"""The flight record's parts alone: the track listener (vehicle time, duplicates, distance,
events), the image archive's bounds, and the no-progress rule."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from uav_soil.flight._record import FlightRecorder, same_place
from uav_soil.records._events import EventLog, ImageArchive, TrackWriter
from uav_soil.vehicle._link import mavlink
from uav_soil.vehicle._targets import Capture
from uav_soil.vehicle._vehicle import FlightMode, Telemetry


def _stats() -> SimpleNamespace:
    return SimpleNamespace(distance_m=0.0, last_pos=None, t0_boot_ms=None, t_boot_ms=0,
                           track_rows=0, steps=0, t0_wall=0.0)


def _received(msg: object, sysid: int = 1) -> object:
    """``msg`` with a sender, as pymavlink's decoder gives it one."""
    msg._header = mavlink.MAVLink_header(0, srcSystem=sysid, srcComponent=1)  # type: ignore[attr-defined]
    return msg


def _local(t_ms: int, x: float, y: float, z: float, sysid: int = 1) -> object:
    m = mavlink.MAVLink_local_position_ned_message(t_ms, x, y, z, 0.0, 0.0, 0.0)
    return _received(m, sysid)


def test_track_rows_follow_the_vehicle_clock_skip_duplicates_and_sum_the_path(
        tmp_path: Path) -> None:
    tel = Telemetry(armed=True, mode=FlightMode.OFFBOARD)
    vehicle = SimpleNamespace(sysid=1, tel=tel)
    events = EventLog(tmp_path / "events.jsonl")
    track = TrackWriter(tmp_path / "track.csv")
    st = _stats()
    rec = FlightRecorder(vehicle, events, track, st)  # type: ignore[arg-type]
    path = [(1000, 0.0, 0.0, -2.0), (1200, 3.0, 4.0, -2.0), (1200, 3.0, 4.0, -2.0),
            (1400, 3.0, 4.0, -4.0)]
    for t_ms, n, e, d in path:
        tel.north_m, tel.east_m, tel.down_m = n, e, d  # the vehicle's own listener ran first
        rec.on_message(_local(t_ms, n, e, d))
    tel.north_m = 99.0
    rec.on_message(_local(1600, 99.0, 0.0, 0.0, sysid=7))  # another vehicle: not ours
    rec.on_message(_received(mavlink.MAVLink_event_message(
        0, 0, 0x0102, 1300, 4, 0x04, [9] + [0] * 39)))
    rec.on_message(_received(mavlink.MAVLink_event_message(  # the same event re-sent
        0, 0, 0x0102, 1300, 4, 0x04, [9] + [0] * 39)))
    track.close()
    track.write(north_m=1.0)  # after close: dropped, not an error
    events.close()
    with (tmp_path / "track.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [float(r["t_vehicle_s"]) for r in rows] == [0.0, 0.2, 0.4]
    assert [int(r["time_boot_ms"]) for r in rows] == [1000, 1200, 1400]
    assert st.distance_m == pytest.approx(5.0 + 2.0) and st.track_rows == 3
    assert float(rows[-1]["distance_m"]) == pytest.approx(7.0)
    ev = [json.loads(ln) for ln in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert [e["event"] for e in ev] == ["autopilot_event"]
    assert ev[0]["id"] == 0x0102 and ev[0]["level"] == "warning"
    assert ev[0]["arguments_hex"] == "09"


def test_image_archive_is_bounded_in_count_and_bytes(tmp_path: Path) -> None:
    png = b"\x89PNG" + b"x" * 96
    arch = ImageArchive(tmp_path / "images", max_images=3, max_bytes=250)
    saved = [arch.save(step=i, index=10 + i, data=png, time_s=1.5 * i, north_m=1.0,
                       east_m=2.0, height_m=3.0, yaw_deg=0.0, level=2, soil_fraction=0.5)
             for i in range(5)]
    arch.close()
    assert [p is not None for p in saved] == [True, True, False, False, False]  # 250 bytes
    assert arch.saved == 2 and arch.bytes == 200 and arch.skipped == 3
    with (tmp_path / "images" / "poses.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["file"] for r in rows] == ["step0000_img10.png", "step0001_img11.png"]
    assert (tmp_path / "images" / rows[1]["file"]).read_bytes() == png
    assert arch.save(step=9, index=0, data=None, time_s=0.0, north_m=0.0, east_m=0.0,
                     height_m=0.0, yaw_deg=0.0, level=0, soil_fraction=0.0) is None
    with pytest.raises(ValueError):
        ImageArchive(tmp_path, max_images=-1)


def test_same_place_is_within_the_tolerance_at_the_same_heading() -> None:
    img = np.zeros((25, 25), np.uint8)

    def cap(n: float, e: float, h: float, yaw: float = 0.0) -> Capture:
        return Capture(image=img, north_m=n, east_m=e, height_m=h, yaw_deg=yaw)

    assert same_place(cap(1.0, 2.0, 3.0), cap(1.1, 2.1, 3.05), tol_m=0.25)
    assert not same_place(cap(1.0, 2.0, 3.0), cap(1.0, 2.0, 3.54), tol_m=0.25)  # a level
    assert not same_place(cap(1.0, 2.0, 3.0, 0.0), cap(1.0, 2.0, 3.0, 90.0), tol_m=0.25)
    assert same_place(cap(1.0, 2.0, 3.0, 359.0), cap(1.0, 2.0, 3.0, 1.0), tol_m=0.25)
    assert not same_place(cap(math.nan, 2.0, 3.0), cap(1.0, 2.0, 3.0), tol_m=0.25)


def test_settling_counts_only_samples_after_the_setpoint_went_out() -> None:
    """A vehicle already within the tolerance of a new, nearby setpoint has not arrived: only
    samples that arrived after the setpoint was sent count; exactly on it and at rest is
    arrival at once; near it, a window of SETTLE_WINDOW_S of the vehicle's clock whose mean
    is within the tolerance (a push off it keeps the mean off until the window is clean)."""
    from uav_soil.flight._record import SETTLE_WINDOW_S, Settling
    from uav_soil.vehicle._targets import Setpoint

    sp = Setpoint(1.0, 2.0, -3.0, 0.0)
    tel = Telemetry(north_m=1.09, east_m=2.0, down_m=-3.0, vn_m_s=0.0, ve_m_s=0.0,
                    vd_m_s=0.0, yaw_deg=0.0, time_boot_ms=10_000, updated=100.0)
    s = Settling(sp, tol_m=0.25)
    assert not s.settled(tel, None)  # not sent yet
    tel.time_boot_ms += 5000
    assert not s.settled(tel, 100.5)  # a sample from before the send, however long ago

    def samples(n: int, north_m: float) -> list[bool]:
        out = []
        for _ in range(n):
            tel.updated += 0.1
            tel.time_boot_ms += 100
            tel.north_m = north_m
            out.append(s.settled(tel, 100.5))
        return out
    window = int(round(SETTLE_WINDOW_S * 10))
    tel.updated = 100.6  # from here on, samples that came after the send
    assert samples(window, 1.09) == [False] * window  # fresh and near: the window fills
    assert samples(1, 1.09) == [True] and s.error_m == pytest.approx(0.09)
    s = Settling(sp, tol_m=0.25)
    assert samples(window - 2, 1.09) == [False] * (window - 2)
    assert samples(3, 2.5) == [False] * 3  # pushed off: the mean is off
    assert samples(window + 1, 1.09)[-1]  # settled once the window is clean again
    exact = Settling(sp, tol_m=0.25)
    tel.north_m = 1.0 + 1e-6
    assert exact.settled(tel, 100.5)  # exactly there and at rest: at once
    tel.vn_m_s = 0.2
    assert not Settling(sp, tol_m=0.25).settled(tel, 100.5)  # exactly there but moving
