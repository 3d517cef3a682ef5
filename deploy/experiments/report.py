"""``runs.csv`` (one row per run) and ``summary.json`` (per configuration and density)."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from deploy.experiments.execute import RunRecord
from deploy.experiments.plan import Plan
from deploy.experiments.stats import mean_ci

LEAD_COLUMNS: tuple[str, ...] = (
    "run_id", "config", "density", "seed", "status", "error", "log", "resumed", "run_wall_s",
)  # fmt: skip

# The metrics summarised per group: name → (results path, unit).
METRICS: dict[str, tuple[str, str]] = {
    "time_s": ("exploration_time_s", "sim s"),
    "area_m2": ("mapped_area_m2", "m²"),  # the team's map (the paper's "area explored")
    "seen_area_m2": ("explored_area_m2", "m²"),  # ground truth: seen by any scan
    "explored_fraction": ("explored_fraction", ""),
    "planners_employed": ("workers_employed.planner", ""),
    "explorers_employed": ("workers_employed.explorer", ""),
    "time_over_lower_bound": ("time_over_lower_bound", ""),
    "reallocations": ("reallocations", ""),
}


def flatten(doc: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts become dotted keys; lists become compact JSON text (plus a ``.count``)."""
    out: dict[str, Any] = {}
    for key, value in doc.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        elif isinstance(value, list | tuple):
            out[name] = json.dumps(value, separators=(",", ":"), sort_keys=True)
            out[name + ".count"] = len(value)
        else:
            out[name] = value
    return out


def run_row(rec: RunRecord) -> dict[str, Any]:
    row: dict[str, Any] = {
        "run_id": rec.spec.run_id,
        "config": rec.spec.config,
        "density": rec.spec.density,
        "seed": rec.spec.seed,
        "status": rec.status,
        "error": rec.error,
        "log": rec.log,
        "resumed": rec.resumed,
        "run_wall_s": round(rec.wall_s, 3),
    }
    if rec.results is not None:
        for k, v in flatten(rec.results).items():
            row.setdefault(k, v)
    return row


def write_runs_csv(records: Sequence[RunRecord], path: Path) -> list[str]:
    rows = [run_row(r) for r in records]
    columns = list(LEAD_COLUMNS)
    for row in rows:
        for k in row:
            if k not in columns:
                columns.append(k)
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, restval="")
        w.writeheader()
        for row in rows:
            w.writerow({k: _cell(v) for k, v in row.items()})
    return columns


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    return v


def metric(results: Mapping[str, Any], dotted: str) -> float | None:
    """A numeric field of a results dict by dotted path (None when absent or not a number)."""
    cur: Any = results
    for part in dotted.split("."):
        if not isinstance(cur, Mapping) or part not in cur:
            return None
        cur = cur[part]
    if isinstance(cur, bool) or not isinstance(cur, int | float):
        return None
    return float(cur) if math.isfinite(cur) else None


def ok_results(records: Iterable[RunRecord]) -> list[RunRecord]:
    return [r for r in records if r.status == "ok" and r.results is not None]


def group_summary(plan: Plan, records: Sequence[RunRecord]) -> list[dict[str, Any]]:
    """Per (configuration, density): counts and mean ± 95 % t-CI of each metric."""
    out: list[dict[str, Any]] = []
    for cfg in plan.configs:
        for d in plan.densities:
            recs = [r for r in records if r.spec.config == cfg.key and r.spec.density == d]
            good = ok_results(recs)
            entry: dict[str, Any] = {
                "config": cfg.key,
                "label": cfg.label,
                "density": d,
                "runs": len(recs),
                "n": len(good),
                "failed": len(recs) - len(good),
                "timed_out": sum(1 for r in good if r.results and r.results.get("timed_out")),
                "timeout_s": cfg.timeout_s,
            }
            for name, (path, _unit) in METRICS.items():
                vals = [metric(r.results, path) for r in good if r.results is not None]
                entry[name] = mean_ci([v for v in vals if v is not None]).as_dict()
            out.append(entry)
    return out


def write_summary(
    plan: Plan,
    records: Sequence[RunRecord],
    path: Path,
    *,
    wall_time_s: float,
    jobs: int,
    hosting: str,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "experiment": plan.kind,
        "wall_time_s": round(wall_time_s, 3),
        "jobs": jobs,
        "hosting": hosting,
        "settings": {
            "world_size_m": plan.settings.world_size_m,
            "cell_size": plan.settings.cell_size,
            "timeout_scale": plan.settings.timeout_scale,
            "densities": list(plan.densities),
            "seeds": list(plan.seeds),
            "configs": [c.key for c in plan.configs],
        },
        "runs": {
            "total": len(records),
            "ok": sum(1 for r in records if r.status == "ok"),
            "failed": sum(1 for r in records if r.status == "failed"),
            "resumed": sum(1 for r in records if r.resumed),
            "timed_out": sum(
                1 for r in ok_results(records) if r.results and r.results.get("timed_out")
            ),
        },
        "failed_runs": [
            {"run_id": r.spec.run_id, "error": r.error, "log": r.log}
            for r in records
            if r.status == "failed"
        ],
        "groups": group_summary(plan, records),
    }
    if extra:
        doc.update(extra)
    path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return doc
