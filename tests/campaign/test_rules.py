"""The decision rules are registered once and run the same way on both paths."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from uav_soil.campaign import CampaignConfig, run_trial
from uav_soil.errors import ConfigError
from uav_soil.search import MethodSpec, SearchPolicy, rules
from uav_soil.search.rules import heuristic, naive, ours
from uav_soil.search.rules._blobrun import BlobRun


@pytest.fixture
def mirror() -> Iterator[str]:
    """A fifth kind, registered as a new rule module would register it: the heuristic's
    step under another name, so its episodes must be the heuristic's."""
    rules.register("mirror", lambda ctx: BlobRun(heuristic.step, ctx))
    try:
        yield "mirror"
    finally:
        rules.unregister("mirror")


def test_a_kind_the_compiled_loop_does_not_know_takes_the_plain_path(mirror: str) -> None:
    """Before the registry, a kind added to PolicyKind made the campaign raise KeyError in
    run_fast (the compiled loop's fixed table of kinds)."""
    assert mirror in rules.kinds() and MethodSpec.parse(f"{mirror}+lissajous").kind == mirror
    cfg = CampaignConfig(trials=6, seed=11, thetas=(0.7, 0.2),
                         methods=("heuristic+lissajous", f"{mirror}+lissajous"))
    for t in range(0, 6, 2):
        rows = run_trial(cfg, t)
        assert rows == run_trial(cfg, t, use_fast=False)
        ref = [r for r in rows if r["method"] == "heuristic+lissajous"]
        new = [r for r in rows if r["method"] == f"{mirror}+lissajous"]
        assert len(new) == len(ref) == 2
        for a, b in zip(ref, new, strict=True):
            assert {**a, "method": None} == {**b, "method": None}


def test_an_unknown_kind_is_one_clear_error() -> None:
    with pytest.raises(ConfigError, match="unknown method"):
        MethodSpec.parse("nosuch+lissajous")
    with pytest.raises(ConfigError, match="no decision rule 'nosuch'"):
        SearchPolicy(MethodSpec("nosuch", "lissajous"), center=(5.0, 5.0),
                     bounds=(0.0, 0.0, 10.0, 10.0))
    with pytest.raises(ValueError, match="already registered"):
        rules.register("ours", lambda ctx: BlobRun(ours.step, ctx))


def test_both_paths_run_the_rules_own_step_functions() -> None:
    """The compiled loop calls the very functions the plain path interprets (no copy)."""
    from uav_soil.search import _fast

    assert (_fast._naive.step, _fast._heuristic.step, _fast._ours.step) == (
        naive.step, heuristic.step, ours.step)
    for kind, step in (("naive", naive.step), ("heuristic", heuristic.step),
                       ("ours", ours.step)):
        pol = SearchPolicy(MethodSpec(kind, "lissajous"), center=(500.0, 500.0),
                           bounds=(0.0, 0.0, 999.0, 999.0))
        assert pol._rule.step is step  # type: ignore[attr-defined]


def test_a_new_method_is_one_module_in_the_rules_package(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """A module dropped beside the built-in rules is found on first use: its kind parses,
    flies through SearchPolicy and runs in the campaign (on the plain path)."""
    import sys

    (tmp_path / "hover.py").write_text(
        "from uav_soil.search.rules import register\n"
        "from uav_soil.search.rules._blobrun import BlobRun\n"
        "from uav_soil.search.rules.naive import step\n"
        "register('hover', lambda ctx: BlobRun(step, ctx, needs_blob=False))\n")
    monkeypatch.setattr(rules, "__path__", [*rules.__path__, str(tmp_path)])
    monkeypatch.setattr(rules, "_loaded", False)
    try:
        assert "hover" in rules.kinds()
        cfg = CampaignConfig(trials=2, seed=4, thetas=(0.7,),
                             methods=("lissajous", "hover+lissajous"))
        rows = run_trial(cfg, 1)
        assert rows[0]["steps"] == rows[1]["steps"] and rows[1]["method"] == "hover+lissajous"
    finally:
        rules.unregister("hover")
        sys.modules.pop("uav_soil.search.rules.hover", None)
