"""Rules for the whole suite: under CI a skip is a failure, and so is a run of no tests.

A test that skips because something is missing (numba, Ray, MAVSDK, MAVProxy, chromium, a
wheel build) checked nothing, and a green run would say it had. So when ``CI`` is set (as
``.ci/run`` is run, ``CI=true``), every skip fails the run and is listed with its reason, except
the opt-in real-PX4 suite (``tests/sitl``, marker ``sitl``), which needs a PX4 build CI does
not have. pytest's "no tests ran" (exit code 5) fails the same way. Outside CI a skip stays a
skip (``-ra`` prints its reason), so a laptop without chromium can still run the rest.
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
