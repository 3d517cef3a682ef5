"""Random synthetic teams for benchmarks and property tests (seeded, no clock)."""

from __future__ import annotations

import numpy as np

from agents.coordination.team import TeamConfig

__all__ = ["synthetic_team"]

_SENSORS = ("laser", "sonar", "camera")


def synthetic_team(robots: int, tasks: int, seed: int = 0) -> TeamConfig:
    """A team of ``robots`` workers (mothers and daughters) and ``tasks`` tasks with random
    capabilities and requirements drawn from ``seed``.

    Requirements are drawn below typical capabilities so each task has a good share of
    capable robots; quantities are about half of ``robots / tasks``.  Every task monitors
    ``sense.area``, ``act.distance`` and ``comm.acked``.
    """
    if robots < 0 or tasks < 0:
        raise ValueError(f"robots and tasks must be ≥ 0, got {robots!r}, {tasks!r}")
    rng = np.random.default_rng(seed)
    robot_list = []
    for j in range(robots):
        caps = {
            "proc": {"benchmark": float(rng.uniform(1, 100)),
                     "memory": float(rng.uniform(64, 4096))},
            "comm": {"bandwidth": float(rng.uniform(1, 10)), "range": float(rng.uniform(10, 100))},
            "sense": {s: float(rng.uniform(0, 5)) for s in _SENSORS if rng.random() < 0.8},
            "act": {"battery": float(rng.uniform(10, 100)),
                    "base_size": float(rng.uniform(0.1, 0.5)),
                    "base_performance": float(rng.uniform(0.1, 0.5)),
                    "manipulator": float(rng.choice([0.0, 1.0]))},
        }
        robot_list.append({
            "name": f"r{j:05d}",
            "tier": "mother" if rng.random() < 0.2 else "daughter",
            "drive": "tracked" if rng.random() < 0.15 else "wheeled",
            "capabilities": caps,
        })
    task_list = []
    quantity = max(1, robots // max(1, tasks) // 2)
    for i in range(tasks):
        sensor = _SENSORS[i % len(_SENSORS)]
        task_list.append({
            "name": f"t{i:03d}",
            "quantity": quantity,
            "requires": {
                "proc": {"benchmark": float(rng.uniform(0, 30)),
                         "memory": float(rng.uniform(0, 1024))},
                "comm": {"bandwidth": float(rng.uniform(0, 3))},
                "sense": {sensor: float(rng.uniform(0, 2))},
                "act": {"base_performance": float(rng.uniform(0, 0.2))},
            },
            "weights": {
                "proc": {"benchmark": float(rng.uniform(0, 1)), "memory": float(rng.uniform(0, 1))},
                "sense": {sensor: float(rng.uniform(0, 1))},
                "act": {"base_performance": float(rng.uniform(0, 1)),
                        "battery": float(rng.uniform(0, 1))},
            },
            "achievement_weights": {"sense": {"area": 1.0}, "act": {"distance": 1.0},
                                    "comm": {"acked": 1.0}},
            "category_weights": {"sense": 0.8, "act": 0.15, "comm": 0.05},
        })
    return TeamConfig.model_validate({"tasks": task_list, "robots": robot_list})
