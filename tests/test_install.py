"""Installation as a newcomer meets it: a wheel built from this tree and installed on its own
(not editable, no checkout in sight) finds its shipped missions and dry-runs the default one.

Slow (a wheel build and a venv, ~15 s); it skips, saying why, when no wheel can be built here
(no setuptools >= 77 reachable for the isolated build).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_SKIP = {".git", ".venv", "runs", "build", "dist", ".pytest_cache", ".mypy_cache", ".ruff_cache",
         "__pycache__", "missions"}


def _copy_tree(dest: Path) -> None:
    """The source tree without caches, builds and the checkout's ``missions`` symlink."""
    def ignore(folder: str, names: list[str]) -> set[str]:
        top = Path(folder).resolve() == REPO
        return {n for n in names if (n in _SKIP and (top or n != "missions"))
                or n.endswith(".egg-info")}
    shutil.copytree(REPO, dest, ignore=ignore, symlinks=True)


@pytest.mark.timeout(400)
def test_wheel_installed_alone_flies_the_default_dry_run(tmp_path: Path) -> None:
    src = tmp_path / "src"
    _copy_tree(src)
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                            str(wheels), str(src)], capture_output=True, text=True, timeout=240)
    if build.returncode != 0:
        pytest.skip("cannot build a wheel here (isolated build needs setuptools>=77 from a "
                    f"package index): {build.stderr.strip().splitlines()[-1:]}")
    (wheel,) = wheels.glob("uav_soil-*.whl")

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    py = env_dir / "bin" / "python"
    purelib = Path(subprocess.check_output(
        [py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], text=True)
        .strip())
    # The dependencies come from this interpreter's site-packages as a plain path (appended,
    # so its editable uav_soil hook is not run and cannot shadow the wheel).
    (purelib / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps",
                    "--no-index", "-q", str(wheel)], check=True, timeout=120,
                   capture_output=True)

    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    where = subprocess.run([py, "-c", "import uav_soil; print(uav_soil.__file__)"], cwd=work,
                           env=env, capture_output=True, text=True, timeout=60, check=True)
    assert Path(where.stdout.strip()).is_relative_to(env_dir), where.stdout

    exe = env_dir / "bin" / "uav-soil"
    listed = subprocess.run([exe, "missions"], cwd=work, env=env, capture_output=True,
                            text=True, timeout=60)
    assert listed.returncode == 0, listed.stderr
    assert "paper-high-visibility" in listed.stdout and str(env_dir) in listed.stdout

    dry = subprocess.run([exe, "fly", "--dry-run"], cwd=work, env=env, capture_output=True,
                         text=True, timeout=120)
    assert dry.returncode == 0, dry.stderr
    assert "paper-high-visibility" in dry.stdout and "fits" in dry.stdout

    copied = subprocess.run([exe, "missions", "--copy", "field-survey"], cwd=work, env=env,
                            capture_output=True, text=True, timeout=60)
    assert copied.returncode == 0, copied.stderr
    dry2 = subprocess.run([exe, "fly", "--dry-run", "--mission", "field-survey.toml"], cwd=work,
                          env=env, capture_output=True, text=True, timeout=120)
    assert dry2.returncode == 0 and "field-survey" in dry2.stdout, dry2.stderr


def test_documented_log_tool_reads_a_tlog(tmp_path: Path) -> None:
    """docs/flying.md offers mavlogdump.py (installed with pymavlink) for flight.tlog."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import common as mavlink

    tlog = tmp_path / "flight.tlog"
    with tlog.open("wb") as f:
        mav = mavlink.MAVLink(f, srcSystem=1, srcComponent=1)
        for i in range(5):
            msg = mavlink.MAVLink_global_position_int_message(
                i * 100, 473977420 + i * 10, 85455940 + i * 10, 488000, 5000, 0, 0, 0, 0)
            f.write(int((1.7e9 + i) * 1e6).to_bytes(8, "big") + msg.pack(mav))
    tool = Path(sys.executable).parent / "mavlogdump.py"
    dump = subprocess.run([sys.executable, str(tool), str(tlog)], capture_output=True,
                          text=True, timeout=60, cwd=tmp_path)
    assert dump.returncode == 0, dump.stderr
    assert dump.stdout.count("GLOBAL_POSITION_INT") == 5, dump.stdout
