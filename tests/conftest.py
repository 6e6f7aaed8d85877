"""Rules for the whole suite: under CI a skip is a failure, and so is a run of no tests.

A test that skips because something is missing (numba, Ray, MAVSDK, MAVProxy, chromium, a
wheel build) checked nothing, and a green run would say it had. So when ``CI`` is set (as
``.ci/run`` is run, ``CI=true``), every skip fails the run and is listed with its reason, except
the opt-in real-PX4 suite (``tests/sitl``, marker ``sitl``), which needs a PX4 build CI does
not have. pytest's "no tests ran" (exit code 5) fails the same way. Outside CI a skip stays a
skip (``-ra`` prints its reason), so a laptop without chromium can still run the rest.

The ``slow`` marker (tests of more than ~10 s on the project's 2-core machine, listed in
:data:`SLOW` so that test files need no edit): ``pytest -m "not slow"`` is the quick local
loop; CI and ``make test`` run everything.
"""

from __future__ import annotations

import os

import pytest

OPT_IN_MARKER = "sitl"
OPT_IN_DIR = "tests/sitl/"


def under_ci() -> bool:
    """``CI`` set to anything but an empty string, 0, false or no (GitHub, GitLab and our
    ``.ci/run`` set ``CI=true``)."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


class SkipLedger:
    """Every skip of the run, collection included, with its reason (the opt-in suite's and
    expected failures, which pytest also reports as skipped, left out)."""

    def __init__(self) -> None:
        self.skips: list[tuple[str, str]] = []

    def _record(self, report: pytest.TestReport | pytest.CollectReport) -> None:
        if report.skipped and not hasattr(report, "wasxfail") and not _opt_in(report):
            self.skips.append((report.nodeid or "(collection)", _reason(report)))

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        self._record(report)

    def pytest_collectreport(self, report: pytest.CollectReport) -> None:
        self._record(report)


def _reason(report: pytest.TestReport | pytest.CollectReport) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2]).removeprefix("Skipped: ")
    return str(longrepr)


def _opt_in(report: pytest.TestReport | pytest.CollectReport) -> bool:
    if OPT_IN_MARKER in getattr(report, "keywords", {}):
        return True
    return report.nodeid.replace(os.sep, "/").startswith(OPT_IN_DIR)


def _ledger(config: pytest.Config) -> SkipLedger:
    plugin = config.pluginmanager.get_plugin(_LEDGER)
    assert isinstance(plugin, SkipLedger)
    return plugin


_LEDGER = "uav-soil-skip-ledger"


def pytest_configure(config: pytest.Config) -> None:
    config.pluginmanager.register(SkipLedger(), _LEDGER)


SLOW = (
    # node ids, or their start (a module, a test with all its parameters); measured with
    # `pytest --durations=40` (README, "Testing")
    "tests/agent/test_flight_record.py",  # three CLI flights, one at 10x
    "tests/agent/test_fly_fence.py::test_fly_sim_uploads_the_field_fence_then_takes_off",
    "tests/agent/test_sampling_flight.py::test_a_ground_station_taking_over_during_the_landing",
    "tests/agent/test_sampling_flight.py::test_the_shipped_zone_mission_flies_its_zones",
    "tests/agent/test_sampling_flight.py::test_pause_holds_in_a_transit_between_cells",
    "tests/campaign/test_compile.py::test_cold_cache_is_announced_then_warm_runs_are_silent",
    "tests/campaign/test_fast.py::test_episodes_refilling_their_draws_mid_step_are_unchanged",
    "tests/campaign/test_fast.py::test_fast_campaign_equals_run_episode",
    "tests/campaign/test_ray.py",
    "tests/sim_vehicle/test_fuzz.py::test_sans_io_fuzz_100k_packets",
    "tests/sim_vehicle/test_mavproxy.py",
    "tests/test_cli_inputs.py::test_one_seed_one_world_and_one_default",
    "tests/test_cli_inputs.py::test_a_flight_that_finds_nothing_says_why",
    "tests/test_install.py::test_wheel_installed_alone_flies_the_default_dry_run",
    "tests/test_startup.py::test_env_registers_in_either_import_order",
    "tests/web/test_browser.py::test_live_flight_watched_paused_and_aborted_from_the_page",
    "tests/web/test_browser.py::test_replay_reaches_the_found_point",
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        nodeid = item.nodeid.replace(os.sep, "/")
        if any(nodeid.startswith(s) for s in SLOW):
            item.add_marker(pytest.mark.slow)


@pytest.hookimpl(trylast=True)
def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if not under_ci():
        return
    if _ledger(session.config).skips and session.exitstatus == pytest.ExitCode.OK:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
    if session.exitstatus == pytest.ExitCode.NO_TESTS_COLLECTED:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter, exitstatus: int,
                            config: pytest.Config) -> None:
    if not under_ci():
        return
    skips = _ledger(config).skips
    if skips:
        terminalreporter.section("skipped under CI: each one fails the run", sep="=",
                                 red=True, bold=True)
        for nodeid, reason in skips:
            terminalreporter.line(f"SKIP {nodeid}: {reason}", red=True)
        terminalreporter.line(f"{len(skips)} skipped test(s) outside the opt-in "
                              f"'{OPT_IN_MARKER}' suite: CI fails (install what they need)")
    if exitstatus == pytest.ExitCode.NO_TESTS_COLLECTED:
        terminalreporter.line("no tests ran: under CI that is a failure", red=True)
