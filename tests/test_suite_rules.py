"""The suite's own rules (tests/conftest.py), run on small test files in a pytest of their own:
under ``CI=true`` a skip fails the run and is listed with its reason, the opt-in SITL suite
and expected failures excepted, and a run of no tests fails; without CI a skip is a skip. And
``make chromium`` fails when it cannot install the browser that the browser tests need."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT_CONFTEST = Path(__file__).with_name("conftest.py")
REPO = ROOT_CONFTEST.parents[1]

SKIPS = '''
import pytest

def test_runs():
    assert 1 + 1 == 2

def test_needs_a_widget():
    pytest.skip("no widget here (apt-get install widget)")
'''

SKIP_AT_IMPORT = '''
import pytest
pytest.importorskip("a_module_that_is_not_installed_anywhere")

def test_never_collected():
    pass
'''

ALLOWED = '''
import pytest

def test_runs():
    pass

@pytest.mark.sitl
@pytest.mark.skip(reason="PX4_SIH_BUILD is not set")
def test_px4():
    pass

@pytest.mark.xfail(reason="known", strict=True)
def test_known():
    assert False
'''


def run(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch, ci: str | None,
        **files: str) -> pytest.RunResult:
    pytester.makeconftest(ROOT_CONFTEST.read_text())
    pytester.makeini("[pytest]\nmarkers =\n    sitl: opt in\n")
    if files:
        pytester.makepyfile(**files)
    if ci is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", ci)
    return pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider")


def test_an_injected_skip_fails_under_ci_with_its_reason(
        pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    r = run(pytester, monkeypatch, "true", test_widget=SKIPS)
    assert r.ret == pytest.ExitCode.TESTS_FAILED
    r.assert_outcomes(passed=1, skipped=1)
    r.stdout.fnmatch_lines([
        "*skipped under CI: each one fails the run*",
        "SKIP test_widget.py::test_needs_a_widget: no widget here (apt-get install widget)",
    ])


def test_the_same_skip_passes_without_ci(pytester: pytest.Pytester,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    for ci in (None, "", "false", "0"):
        r = run(pytester, monkeypatch, ci, test_widget=SKIPS)
        assert r.ret == pytest.ExitCode.OK, (ci, r.stdout.str())
        assert "skipped under CI" not in r.stdout.str()


def test_a_module_skipped_at_import_fails_under_ci(pytester: pytest.Pytester,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    r = run(pytester, monkeypatch, "1", test_importorskip=SKIP_AT_IMPORT, test_ok=ALLOWED)
    assert r.ret == pytest.ExitCode.TESTS_FAILED
    r.stdout.fnmatch_lines(["SKIP test_importorskip.py: could not import "
                            "'a_module_that_is_not_installed_anywhere'*"])


def test_the_opt_in_sitl_suite_and_expected_failures_do_not_fail_ci(
        pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    r = run(pytester, monkeypatch, "true", test_ok=ALLOWED)
    assert r.ret == pytest.ExitCode.OK, r.stdout.str()
    r.assert_outcomes(passed=1, skipped=1, xfailed=1)
    assert "skipped under CI" not in r.stdout.str()


def test_no_tests_is_a_failure_under_ci(pytester: pytest.Pytester,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    r = run(pytester, monkeypatch, "true")
    assert r.ret == pytest.ExitCode.TESTS_FAILED
    r.stdout.fnmatch_lines(["*no tests ran: under CI that is a failure*"])
    assert run(pytester, monkeypatch, None).ret == pytest.ExitCode.NO_TESTS_COLLECTED


def _make_chromium(tmp_path: Path, ci: str | None) -> subprocess.CompletedProcess[str]:
    """``make chromium`` where no chromium is installed and apt-get fails (a stub first on
    PATH: the real one would need the network, and must not be broken)."""
    stub = tmp_path / "bin"
    stub.mkdir(exist_ok=True)
    apt = stub / "apt-get"
    apt.write_text("#!/bin/sh\necho 'E: no network (stub)' >&2\nexit 100\n")
    apt.chmod(0o755)
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PATH"] = f"{stub}{os.pathsep}{env.get('PATH', '')}"
    if ci is not None:
        env["CI"] = ci
    return subprocess.run(["make", "--no-print-directory", "-C", str(REPO), "chromium",
                           "CHROMIUM_CMD=no-such-chromium",
                           f"CHROMIUM_PATH={tmp_path / 'no-such-chromium'}"],
                          capture_output=True, text=True, env=env, timeout=60,
                          stdin=subprocess.DEVNULL)


def test_make_chromium_fails_when_it_cannot_install_as_root_or_under_ci(tmp_path: Path
                                                                       ) -> None:
    under_ci = _make_chromium(tmp_path, "true")
    assert under_ci.returncode != 0
    assert "the browser tests cannot run" in under_ci.stderr
    local = _make_chromium(tmp_path, None)
    if os.geteuid() == 0:  # root installs, so a failed install fails with or without CI
        assert local.returncode != 0 and "apt-get could not install" in local.stderr
    else:  # elsewhere it says why the browser tests will skip
        assert local.returncode == 0 and "will skip" in local.stdout


def test_every_slow_entry_names_a_test_that_exists() -> None:
    """A renamed test would silently leave the quick loop's list (tests/conftest.py SLOW)."""
    from tests.conftest import SLOW

    for entry in SLOW:
        path, _, name = entry.partition("::")
        source = (REPO / path).read_text()
        assert not name or f"def {name}" in source, entry
