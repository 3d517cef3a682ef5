"""Garbage on the wire for real: a running team over real processes gets invalid payloads on
every kind of key its agents and the world listen to (deploy.fuzz); every agent must count
each one it heard as rejected, none may crash, and the run must come out exactly as the
same run without the garbage."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.cmd_fuzz import compare, counted, fuzzed_run, truth_of
from deploy.driver import RunOptions, run_sync
from deploy.scenario import parse_scenario
from tests.integration.conftest import small_scenario

pytestmark = pytest.mark.integration


def test_every_invalid_payload_is_counted_and_the_run_is_unchanged(tmp_path: Path) -> None:
    text = small_scenario(timeout=3000)
    clean_sc = parse_scenario(text, source="test")
    paced = parse_scenario(text.replace("[run]\n", "[run]\nspeed = 4.0\n"), source="test")
    run_sync(RunOptions(scenario=clean_sc, out=tmp_path / "clean", seed=3, hosting="processes",
                        draw_map=False, secure=False))  # fmt: skip
    r, report = fuzzed_run(paced, tmp_path / "fuzzed", 3, 600, 400.0, wall_limit_s=240,
                           oversize_every=200)  # fmt: skip
    assert r["outcome"] == "complete"
    # every class of garbage was sent, and some real pulses replayed
    assert set(report.classes) == {"random", "truncated", "wrong_types", "schema", "team",
                                   "kind", "sender", "oversize", "replay"}, report.classes
    cmp = compare(report, tmp_path / "fuzzed")
    assert cmp["mismatched"] == {}, cmp
    assert cmp["counted_rejections"] == cmp["expected_rejections"] > 600
    got = counted(tmp_path / "fuzzed")
    # ... by reason, as the codes name them
    assert {"not_msgpack", "invalid", "schema_version", "other_team", "wrong_kind",
            "sender_mismatch", "oversize", "replayed"} <= set(cmp["by_reason"]), cmp
    assert got["world"]["total"] > 0 and got["gm2"]["total"] == got["gm"]["total"]
    # nothing acted on it: the same run, step for step
    assert truth_of(tmp_path / "fuzzed") == truth_of(tmp_path / "clean")
    for log in (tmp_path / "fuzzed" / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(errors="replace"), log.name
