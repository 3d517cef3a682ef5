"""A fake ``fcoord run``: results with the schema of results.json, from the scenario."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

from deploy.scenario import Scenario


def fake_results(scenario: Scenario, seed: int) -> dict[str, Any]:
    """Deterministic numbers: 3 explorers take 35 % of the time of one; TR feedback saves
    20 % time and adds 10 % area; a little seed noise."""
    explorers = scenario.team.quantities.get("explorer", 3)
    tr = scenario.feedback.tr_feedback
    base = 1000.0 if explorers == 1 else 350.0
    noise = 1.0 + 0.01 * (seed % 5)
    time_s = base * (0.8 if tr else 1.0) * noise * (1 + scenario.world.obstacles)
    area = 1000.0 * (1.1 if tr else 1.0) * noise
    rf = scenario.random_failures
    kind = "PP" if rf.poor_performance else ("PF" if rf.partial_failure else "CF")
    return {
        "scenario": scenario.name,
        "seed": seed,
        "exploration_time_s": round(time_s, 3),
        "mapped_area_m2": round(0.95 * area, 3),
        "explored_area_m2": round(area, 3),
        "explorable_area_m2": 1300.0,
        "explored_fraction": round(area / 1300.0, 6),
        "timed_out": False,
        "workers_employed": {"planner": 1, "explorer": explorers + (2 if tr else 0)},
        "workers_employed_names": {"planner": ["m1"], "explorer": ["d1"]},
        "failures_injected": [{"robot": "d1", "kind": kind, "sim_time_s": 100.0}],
        "failures_detected": [{"robot": "d1", "kind": kind, "sim_time_s": 110.0}],
        "reallocations": 1 if tr else 0,
        "reallocation_changes": 2 if tr else 0,
        "tr_feedback": tr,
        "task_score_feedback": scenario.feedback.task_score_feedback,
        "policy": scenario.feedback.policy,
        "lower_bound_s": 150.0,
        "time_over_lower_bound": round(time_s / 150.0, 4),
        "steps": 1234,
        "timing": {
            "setup_wall_s": 1.0,
            "run_wall_s": 2.0,
            "sim_s": time_s,
            "sim_seconds_per_wall_second": time_s / 2.0,
        },
    }


class FakeRunner:
    """Counts calls; crashes on the run ids (scenario name + seed) it is told to."""

    def __init__(self, crash: set[tuple[str, int]] | None = None, write: bool = True) -> None:
        self.crash = crash or set()
        self.write = write
        self.calls: list[tuple[str, int]] = []
        self._lock = threading.Lock()

    def __call__(self, scenario: Scenario, seed: int, out_dir: Path) -> dict[str, Any]:
        with self._lock:
            self.calls.append((scenario.name, seed))
        if (scenario.name, seed) in self.crash:
            (out_dir / "fcoord-run.log").write_text("Traceback: boom\n", encoding="utf-8")
            raise RuntimeError("the world process died")
        res = fake_results(scenario, seed)
        if self.write:
            (out_dir / "results.json").write_text(json.dumps(res), encoding="utf-8")
        return res

    def terminate_all(self) -> None:
        """Nothing to kill (the CLI hands this to the executor for Ctrl-C)."""
