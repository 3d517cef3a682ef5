"""One experiment end to end: run the plan, then write runs.csv, summary.json, the figures
and the comparison.  ``run_experiment`` takes validated values; the CLI only parses."""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from deploy.experiments.compare import (
    assess,
    baselines_comparison,
    paper_comparison,
    second_measures,
)
from deploy.experiments.execute import ResumeMismatch, Runner, RunRecord, execute
from deploy.experiments.figures import write_figures
from deploy.experiments.plan import Plan
from deploy.experiments.report import write_runs_csv, write_summary
from deploy.experiments.sensitivity import assess_sensitivity, sensitivity_report
from deploy.machine import python_loop_s


class ExperimentError(ValueError):
    """The experiment cannot start (e.g. the output directory holds another experiment)."""


@dataclass(frozen=True, slots=True)
class ExperimentOutcome:
    records: tuple[RunRecord, ...]
    wall_time_s: float  # over all sessions (a resumed experiment adds its earlier ones)
    outputs: tuple[Path, ...]
    session_wall_s: float = 0.0

    @property
    def failed(self) -> int:
        return sum(1 for r in self.records if r.status == "failed")


def run_experiment(
    plan: Plan,
    out: Path,
    runner: Runner,
    *,
    jobs: int = 1,
    resume: bool = False,
    hosting: str = "processes",
    progress: TextIO | None = sys.stderr,
    on_interrupt: Callable[[], None] | None = None,
    on_record: Callable[[RunRecord], None] | None = None,
) -> ExperimentOutcome:
    runs_dir = out / "runs"
    if not resume and runs_dir.is_dir() and any(runs_dir.iterdir()):
        raise ExperimentError(
            f"{out} already holds runs; pass --resume to finish them or choose a new --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    sessions = _sessions(out / "experiment.json") if resume else []
    loop_s = python_loop_s()  # this machine's speed today, beside the wall time
    t0 = time.monotonic()
    try:
        records = execute(
            plan.runs,
            out,
            runner,
            jobs=jobs,
            resume=resume,
            progress=progress,
            on_interrupt=on_interrupt,
            on_record=on_record,
        )
    except ResumeMismatch as exc:
        raise ExperimentError(str(exc)) from exc
    wall = time.monotonic() - t0
    sessions.append(
        {"wall_time_s": round(wall, 3), "ran": sum(not r.resumed for r in records), "jobs": jobs,
         # at the start and at the end: the machine's speed moves within one session too
         "machine_python_loop_s": loop_s, "machine_python_loop_end_s": python_loop_s()}
    )
    (out / "experiment.json").write_text(
        json.dumps(
            {
                "experiment": plan.kind,
                "commit": source_commit(),
                "run_ids": [s.run_id for s in plan.runs],
                "hosting": hosting,
                "sessions": sessions,
            },
            indent=2,
        )
        + "\n",
        encoding="utf-8",
    )
    total = sum(float(x["wall_time_s"]) for x in sessions)
    outputs = write_outputs(plan, records, out, total, jobs, hosting, sessions)
    return ExperimentOutcome(tuple(records), total, outputs, wall)


def source_commit() -> str:
    """The git commit of the code that made the runs (``+dirty`` with uncommitted changes;
    ``unknown`` outside a git checkout)."""
    import subprocess

    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=10,
                               check=True).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def _sessions(path: Path) -> list[dict[str, Any]]:
    """The wall times of earlier sessions of a resumed experiment (its total adds them)."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    found = doc.get("sessions", []) if isinstance(doc, dict) else []
    return [x for x in found if isinstance(x, dict) and "wall_time_s" in x]


def write_outputs(
    plan: Plan,
    records: list[RunRecord],
    out: Path,
    wall_time_s: float,
    jobs: int,
    hosting: str,
    sessions: list[dict[str, Any]] | None = None,
) -> tuple[Path, ...]:
    csv_path = out / "runs.csv"
    write_runs_csv(records, csv_path)
    summary = write_summary(
        plan,
        records,
        out / "summary.json",
        wall_time_s=wall_time_s,
        jobs=jobs,
        hosting=hosting,
        extra={"sessions": sessions or []},
    )
    if plan.kind == "sensitivity":
        rows = assess_sensitivity(plan, records)
        md = out / "sensitivity.md"
        md.write_text(sensitivity_report(plan, rows, wall_time_s), encoding="utf-8")
        (out / "sensitivity.json").write_text(json.dumps(rows, indent=2) + "\n",
                                              encoding="utf-8")
        return (csv_path, out / "summary.json", md, out / "sensitivity.json")
    figs = write_figures(plan, summary["groups"], out)
    if plan.kind == "table1":
        md = out / "paper_comparison.md"
        claims = assess(plan, records)
        second = assess(plan, records, second_measures())
        md.write_text(paper_comparison(plan, records, wall_time_s, claims, second),
                      encoding="utf-8")
        doc = [c.as_dict() for c in claims] + [
            {**c.as_dict(), "second_measure": True} for c in second]
        (out / "claims.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    else:
        md = out / "comparison.md"
        md.write_text(baselines_comparison(plan, records, wall_time_s), encoding="utf-8")
    extra = (out / "claims.json",) if plan.kind == "table1" else ()
    return (csv_path, out / "summary.json", *figs, md, *extra)
