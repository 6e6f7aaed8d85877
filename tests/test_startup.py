"""Start-up cost of the command line: what `uav-soil` does not import, and the env still
registers whichever of uav_soil and gymnasium is imported first."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def _py(code: str, cwd: Path) -> str:
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, cwd=cwd)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_a_small_campaign_imports_neither_gymnasium_nor_matplotlib(tmp_path: Path) -> None:
    out = _py("import sys\nfrom uav_soil.cli import main\n"
              f"code = main(['experiment', '--trials', '2', '--no-figures', '--quiet', "
              f"'--out', {str(tmp_path / 'run')!r}])\n"
              "print(code, 'gymnasium' in sys.modules, 'matplotlib' in sys.modules)",
              tmp_path)
    assert out.split() == ["0", "False", "False"]


def test_env_registers_in_either_import_order(tmp_path: Path) -> None:
    make = ("env = gym.make('uav_soil/SoilSearch-v0', theta=0.2)\n"
            "print(env.reset(seed=0)[0]['image'].shape)")
    assert _py(f"import uav_soil\nimport gymnasium as gym\n{make}", tmp_path) == "(25, 25)"
    assert _py(f"import gymnasium as gym\nimport uav_soil\n{make}", tmp_path) == "(25, 25)"
    assert _py(f"import uav_soil.env\nimport gymnasium as gym\n{make}", tmp_path) == "(25, 25)"
