"""The architecture, checked: the package graph has no circle and no module is over 500
lines (``python -m uav_soil._layers`` prints the graph)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from uav_soil._layers import ROOT, cycles, layers, package_graph

MAX_LINES = 500
OVER = {"uav_soil/vehicle/_vehicle_io.py": 543}
"""Modules still over the limit, at most this long (a ratchet: one may shrink and leave the
list, none may grow or join it). _vehicle_io holds the receive dispatch, the guards, the
vehicle's clock (lockstep pacing) and the command protocol: the clock is the next seam."""


def test_the_package_graph_has_no_circle() -> None:
    graph = package_graph()
    assert not cycles(graph), cycles(graph)
    assert {"uav_soil.mission", "uav_soil.vehicle", "uav_soil.flight", "uav_soil.records",
            "uav_soil.agent", "uav_soil.web"} <= set(graph)
    order = [p for layer in layers(graph) for p in layer]
    # the agent's packages stack as designed: nothing imports one above it
    for low, high in (("uav_soil.mission", "uav_soil.vehicle"),
                      ("uav_soil.records", "uav_soil.vehicle"),
                      ("uav_soil.vehicle", "uav_soil.flight"),
                      ("uav_soil.flight", "uav_soil.web"), ("uav_soil.web", "uav_soil.agent")):
        assert order.index(low) < order.index(high), (low, high)


def test_a_circle_is_found(tmp_path: Path) -> None:
    for pkg, other in (("a", "b"), ("b", "a")):
        d = tmp_path / "uav_soil" / pkg
        d.mkdir(parents=True)
        (d / "__init__.py").write_text(f"from uav_soil.{other} import x\n")
    (tmp_path / "sim_vehicle").mkdir()
    assert cycles(package_graph(tmp_path)) == [["uav_soil.a", "uav_soil.b"]]


def test_the_command_prints_the_graph() -> None:
    r = subprocess.run([sys.executable, "-m", "uav_soil._layers"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "no circle" in r.stdout and "uav_soil.flight" in r.stdout


def test_no_module_is_over_500_lines() -> None:
    long = {str(p.relative_to(ROOT)): n for top in ("uav_soil", "sim_vehicle")
            for p in (ROOT / top).rglob("*.py")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    grown = {k: n for k, n in long.items() if n > OVER.get(k, MAX_LINES)}
    assert not grown, grown
