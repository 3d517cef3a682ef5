"""Table 1 as data, its mapping to scenarios, and the pairing of worlds and failure draws."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.driver import make_world
from deploy.experiments.configs import (
    TABLE1,
    WorldSettings,
    baseline_configs,
    baseline_scenario,
    failure_window,
    table1_row,
    table1_scenario,
)
from deploy.experiments.plan import baselines_plan, scenario_to_toml, table1_plan
from deploy.scenario import draw_failures, parse_scenario, resolve_team

# The paper's Table 1, copied column by column (A bog %, B planners, C explorers, D TR,
# E task score, F poor performance, G partial failure, H complete failure).
PAPER_TABLE1 = """
1	0	1	1	Yes	Yes	Yes	No	No
2	5	1	1	Yes	Yes	Yes	No	No
3	0	1	1	No	Yes	Yes	No	No
4	5	1	1	No	Yes	Yes	No	No
5	0	1	1	No	No	Yes	No	No
6	5	1	1	No	No	Yes	No	No
7	0	1	3	Yes	Yes	Yes	No	No
8	5	1	3	Yes	Yes	Yes	No	No
9	0	1	3	No	Yes	Yes	No	No
10	5	1	3	No	Yes	Yes	No	No
11	0	1	3	No	No	Yes	No	No
12	5	1	3	No	No	Yes	No	No
13	0	1	3	Yes	Yes	No	Yes	No
14	5	1	3	Yes	Yes	No	Yes	No
15	0	1	3	No	No	No	Yes	No
16	5	1	3	No	No	No	Yes	No
17	0	1	3	Yes	Yes	No	No	Yes
18	5	1	3	Yes	Yes	No	No	Yes
19	0	1	3	No	No	No	No	Yes
20	5	1	3	No	No	No	No	Yes
"""


def _paper_rows() -> list[tuple[object, ...]]:
    rows = []
    for line in PAPER_TABLE1.strip().splitlines():
        cells = line.split("\t")
        rows.append((int(cells[0]), int(cells[1]), int(cells[2]), int(cells[3]), *cells[4:]))
    return rows


def test_table1_matches_the_paper_exactly() -> None:
    paper = _paper_rows()
    assert len(TABLE1) == len(paper) == 20
    for row, expected in zip(TABLE1, paper, strict=True):
        assert (row.row, *row.columns()) == expected
        assert len(row.columns()) == 8
    # exactly one test kind per row
    for row in TABLE1:
        assert row.poor_performance + row.partial_failure + row.complete_failure == 1


def test_table1_row_lookup_rejects_out_of_range() -> None:
    assert table1_row(13).partial_failure
    with pytest.raises(ValueError, match=r"rows 1\.\.20"):
        table1_row(21)


@pytest.mark.parametrize("n", range(1, 21))
def test_scenario_mapping(n: int) -> None:
    row = table1_row(n)
    for density in (0.05, 0.10):
        sc = table1_scenario(row, density, seed=3)
        assert sc.seed == 3
        assert sc.world.size_m == 38.4
        assert sc.world.obstacles == density
        assert sc.world.bog == row.bog_pct / 100
        assert sc.world.file == ""
        assert sc.team.quantities == {"planner": 1, "explorer": row.explorers}
        assert sc.run.timeout_s == (5000.0 if row.explorers == 1 else 15000.0)
        assert sc.feedback.tr_feedback is row.tr_feedback
        assert sc.feedback.task_score_feedback is row.task_score_feedback
        assert sc.feedback.policy == "paper"
        assert sc.failures == ()
        rf = sc.random_failures
        assert (rf.poor_performance, rf.partial_failure, rf.complete_failure) == (
            int(row.poor_performance),
            int(row.partial_failure),
            int(row.complete_failure),
        )
        assert rf.factor == 0.3
        lo, hi = rf.window_s
        assert 0 < lo < hi <= sc.run.timeout_s / 3
        assert parse_scenario(scenario_to_toml(sc)) == sc


def test_failure_window_is_early_and_scales_with_the_world() -> None:
    big = failure_window(38.4, 0.05, 1, 3, 15000.0)
    small = failure_window(8.0, 0.05, 1, 3, 15000.0)
    assert small[1] < big[1] / 10
    one = failure_window(38.4, 0.05, 1, 1, 5000.0)
    assert one[1] > big[1]  # one explorer: slower, so later
    assert failure_window(38.4, 0.05, 1, 1, 30.0) == (10.0, 10.0)  # never past timeout / 3


def test_options_world_size_and_timeout_scale() -> None:
    settings = WorldSettings(world_size_m=8.0, timeout_scale=0.02)
    sc = table1_scenario(table1_row(7), 0.10, 1, settings)
    assert sc.world.size_m == 8.0
    assert sc.run.timeout_s == pytest.approx(300.0)
    with pytest.raises(ValueError, match="timeout_scale"):
        WorldSettings(timeout_scale=0)


def test_plan_subset_ids_and_counts() -> None:
    plan = table1_plan([1, 2], rows=[5, 1, 2, 5])
    assert [c.key for c in plan.configs] == ["1", "2", "5"]
    assert len(plan.runs) == 3 * 2 * 2
    assert plan.runs[0].run_id == "c01-d05-s1"
    assert len({r.run_id for r in plan.runs}) == len(plan.runs)
    full = table1_plan([1, 2, 3, 4, 5])
    assert len(full.runs) == 200 + 4 * 2 * 5  # rows 3, 4, 9, 10 again with relative TS
    assert len(table1_plan([1, 2, 3, 4, 5], relative_ts=False).runs) == 200
    assert {c.key for c in full.configs} >= {"3r", "4r", "9r", "10r"}
    with pytest.raises(ValueError, match=r"1\.\.20"):
        table1_plan([1], rows=[0])
    with pytest.raises(ValueError, match="distinct"):
        table1_plan([1, 1])


def _draw(n: int, seed: int, density: float, tmp: Path) -> tuple[object, ...]:
    sc = table1_scenario(table1_row(n), density, seed)
    d = tmp / f"{n}-{seed}-{density}"
    d.mkdir(exist_ok=True)
    _, team = resolve_team(sc, None, d)
    return draw_failures(sc, team, seed)


@pytest.mark.parametrize("seed", [1, 2, 3, 7])
def test_pairing_same_victim_time_and_mode(seed: int, tmp_path: Path) -> None:
    """Configurations compared in the paper get the same failure draw for a seed."""
    for a, b in ((13, 15), (14, 16), (17, 19), (18, 20), (7, 11), (8, 12), (9, 11), (1, 5), (3, 5)):
        fa = _draw(a, seed, 0.05, tmp_path)
        fb = _draw(b, seed, 0.05, tmp_path)
        assert len(fa) == 1
        assert fa == fb, (a, b, seed)
    # partial failures in rows 13 and 15 differ only in the switches
    pf = _draw(13, seed, 0.10, tmp_path)[0]
    assert pf.kind == "partial_failure" and pf.mode in ("sensor", "drive")  # type: ignore[attr-defined]


def test_pairing_draws_differ_between_seeds(tmp_path: Path) -> None:
    draws = {_draw(13, s, 0.05, tmp_path) for s in range(1, 9)}
    assert len(draws) > 1


def test_pairing_same_world_for_paired_rows() -> None:
    s = WorldSettings(world_size_m=6.4)
    for a, b in ((1, 5), (2, 6), (13, 15), (7, 1)):
        wa = make_world(table1_scenario(table1_row(a), 0.10, 4, s), 4, None)
        wb = make_world(table1_scenario(table1_row(b), 0.10, 4, s), 4, None)
        assert (wa.occupied == wb.occupied).all() and (wa.bog == wb.bog).all()
    w1 = make_world(table1_scenario(table1_row(1), 0.10, 4, s), 4, None)
    w2 = make_world(table1_scenario(table1_row(1), 0.10, 5, s), 4 + 1, None)
    assert not (w1.occupied == w2.occupied).all()


def test_baselines_grid_and_pairing(tmp_path: Path) -> None:
    cfgs = baseline_configs()
    assert len(cfgs) == 12
    plan = baselines_plan(cfgs, [1, 2], densities=(0.05,))
    assert len(plan.runs) == 24
    for failure in ("PP", "PF", "CF"):
        draws = []
        for policy in ("paper", "frontier-nearest", "frontier-coordinated"):
            cfg = next(c for c in cfgs if c.policy == policy and c.failure == failure)
            sc = baseline_scenario(cfg, 0.05, 2)
            assert sc.feedback.policy == policy
            d = tmp_path / f"{policy}-{failure}"
            d.mkdir()
            _, team = resolve_team(sc, None, d)
            draws.append(draw_failures(sc, team, 2))
        assert draws[0] == draws[1] == draws[2] and len(draws[0]) == 1
    none = baseline_scenario(cfgs[0], 0.05, 1)
    assert cfgs[0].failure == "none"
    assert none.random_failures.poor_performance == 0
    assert none.random_failures.complete_failure == 0
