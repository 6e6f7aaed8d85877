"""The experiment and fidelity commands: outputs, figures, the report, and bad arguments."""

from __future__ import annotations

import builtins
import csv
import json
from pathlib import Path
from typing import Any

import pytest

from uav_soil.campaign.figures import FIGURES
from uav_soil.campaign.runner import COLUMNS
from uav_soil.cli import main


def test_experiment_writes_everything(small_run: Path) -> None:
    with (small_run / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == COLUMNS
    assert len(rows) == 16 * 6 * 2
    meta = json.loads((small_run / "config.json").read_text())
    assert meta["config"]["seed"] == 3 and meta["config"]["trials"] == 16
    assert meta["config"]["methods"][-2:] == ["ours+lissajous", "seek+lissajous"]
    assert {"numpy", "opencv", "uav_soil"} <= set(meta["versions"])
    summary = json.loads((small_run / "summary.json").read_text())
    assert summary["episodes"] == 192
    assert len(summary["cells"]) == 6 * 2 * 4
    assert all(r["bound_steps"] for r in rows)  # every map of the run has a true find
    md = (small_run / "summary.md").read_text()
    assert "95 %" in md and "heuristic+lissajous" in md
    assert "seek+lissajous" in md and "## The full-knowledge limit" in md
    assert "Wrong belief" not in md  # no belief thetas


def test_experiment_with_belief_thetas(tmp_path: Path) -> None:
    out = tmp_path / "grid"
    assert main(["experiment", "--trials", "3", "--seed", "4", "--workers", "1", "--quiet",
                 "--no-figures", "--methods", "lissajous", "seek+lissajous",
                 "--thetas", "0.2", "0.7", "--belief-thetas", "0.7", "0.2", "0.45",
                 "--out", str(out)]) == 0
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 2 * 3 * 2
    assert {(r["theta"], r["belief_theta"]) for r in rows} == {
        (t, b) for t in ("0.2", "0.7") for b in ("0.7", "0.2", "0.45")}
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["mismatch"]) == 2 * 3 * 2 * 2
    assert "Wrong belief" in (out / "summary.md").read_text()
    meta = json.loads((out / "config.json").read_text())
    assert meta["config"]["belief_thetas"] == [0.7, 0.2, 0.45]


def test_figures_are_pngs(small_run: Path) -> None:
    for name in FIGURES.values():
        data = (small_run / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name


def test_fidelity_report_from_a_run(small_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "docs" / "paper-fidelity.md"
    assert main(["fidelity", str(small_run), "--out", str(out)]) == 0
    text = out.read_text()
    for key in ("C1", "C2", "C3", "C4", "C5", "C6", "C7"):
        assert f"**{key}**" in text
    assert "--visibility paper" in text and "--on-sighting ascend" in text
    assert "--f-means explore" in text and "--generator literal" in text
    for name in FIGURES.values():
        assert f"(figures/{name})" in text
        assert (tmp_path / "docs" / "figures" / name).is_file()
    verdicts = [ln.split("|")[2].strip() for ln in text.splitlines()
                if ln.startswith("| **C")]
    assert len(verdicts) == 7
    assert set(verdicts) <= {"holds", "partly", "does not hold", "not evaluated"}
    # C7 holds by construction with common random numbers (naive methods fly at zh = 0).
    assert verdicts[6] == "holds"


def test_fidelity_rejects_a_non_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                    ) -> None:
    assert main(["fidelity", str(tmp_path), "--out", str(tmp_path / "x.md")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a campaign directory" in err[0]


@pytest.mark.parametrize(("args", "needle"), [
    (["--methods", "zigzag"], "unknown method"),
    (["--thetas", "0"], "theta"),
    (["--thetas", "-0.7"], "theta"),
    (["--trials", "0"], "--trials"),
    (["--workers", "0"], "--workers"),
    (["--max-steps", "0"], "--max-steps"),
    (["--only-trial", "99"], "trial index 99"),
    (["--backend", "slurm"], "invalid choice"),
])
def test_bad_arguments_exit_2_with_one_line(args: list[str], needle: str, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["experiment", "--trials", "2", "--quiet", "--out", str(tmp_path / "o"), *args]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    assert code == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("uav-soil")]
    assert len(err) == 1 and needle in err[0], err


def test_ray_missing_is_a_clear_error(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    real_import = builtins.__import__

    def fake_import(name: str, *a: Any, **kw: Any) -> Any:
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    code = main(["experiment", "--trials", "2", "--quiet", "--backend", "ray",
                 "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "uav-soil[ray]" in err[0]
    assert not (tmp_path / "o").exists()


def test_plain_engine_gives_the_same_csv(tmp_path: Path) -> None:
    base = ["experiment", "--trials", "3", "--seed", "8", "--quiet", "--no-figures",
            "--workers", "1"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0
    assert main([*base, "--plain", "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "a" / "results.csv").read_bytes() == (
        tmp_path / "b" / "results.csv").read_bytes()
    assert json.loads((tmp_path / "b" / "config.json").read_text())["engine"] == "plain"
