"""Scenario files: errors name the file and field; failure draws come from the seed."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.scenario import (
    ScenarioError,
    default_scenario,
    draw_failures,
    parse_scenario,
    resolve_team,
)


def test_errors_name_the_file_and_the_field_path() -> None:
    text = '[run]\ntimeout_s = -3\n[[failures]]\nkind = "teleport"\nrobot = "d1"\nat_s = 1\n'
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, source="my.toml")
    msg = str(info.value)
    assert "my.toml: run.timeout_s: Input should be greater than 0" in msg
    assert "my.toml: failures[0].kind" in msg


def test_unknown_failure_robot_is_refused() -> None:
    sc = parse_scenario('[[failures]]\nkind = "complete_failure"\nrobot = "zz"\nat_s = 5\n')
    _, team = resolve_team(sc, None)
    with pytest.raises(ScenarioError, match="robot 'zz' is not in the team"):
        draw_failures(sc, team, seed=1)


def test_random_failures_are_drawn_from_the_seed() -> None:
    sc = parse_scenario(
        "[random_failures]\npoor_performance = 1\npartial_failure = 1\ncomplete_failure = 1\n"
        "window_s = [100.0, 400.0]\n"
    )
    _, team = resolve_team(sc, None)
    a, b, c = (draw_failures(sc, team, seed=s) for s in (7, 7, 8))
    assert a == b != c
    assert {f.kind for f in a} == {"poor_performance", "partial_failure", "complete_failure"}
    assert len({f.robot for f in a}) == 3  # distinct victims
    assert all(100.0 <= f.at_s <= 400.0 for f in a)


def test_default_scenario_is_the_papers_team_with_three_scripted_failures() -> None:
    sc = default_scenario()
    assert (sc.world.obstacles, sc.world.bog, sc.world.size_m) == (0.10, 0.05, 38.4)
    assert [f.kind for f in sc.failures] == [
        "poor_performance",
        "partial_failure",
        "complete_failure",
    ]


def test_a_hang_with_robots_as_tasks_is_refused_before_the_run(tmp_path: Path) -> None:
    """A task cannot be SIGSTOPped: said at once (nothing started), not at the breakpoint."""
    from deploy.driver import RunError, RunOptions, run_sync

    text = '[[failures]]\nkind = "hang"\nrobot = "d3"\nat_s = 10\n'
    opts = RunOptions(scenario=parse_scenario(text, source="t.toml"), out=tmp_path / "run",
                      seed=1, hosting="tasks", draw_map=False)  # fmt: skip
    with pytest.raises(RunError, match=r"hang of d3 at 10 s: SIGSTOP and SIGCONT need "
                                       r"--hosting processes"):  # fmt: skip
        run_sync(opts)
    assert not (tmp_path / "run" / "agents.json").exists()  # no agent was started
