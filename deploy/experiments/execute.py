"""Running an experiment's runs: ``--jobs`` at a time, each one a separate ``fcoord run``
process, with resume, a progress bar with ETA, and crashes recorded rather than fatal.

The runner is injected: ``(scenario, seed, out_dir) -> results dict``.  The real one,
:class:`SubprocessRunner`, starts ``sys.executable -m deploy.cli run OUT/input.toml --seed S
--hosting H --out OUT --quiet`` in its own process group (so a stuck run and all its robots
can be killed together) and reads ``OUT/results.json``; tests pass a fake.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TextIO

from deploy.experiments.plan import RunSpec, scenario_to_toml
from deploy.forking import Forked
from deploy.progress import eta_s, hms
from deploy.scenario import Scenario, ScenarioError, load_scenario

Runner = Callable[[Scenario, int, Path], dict[str, Any]]
Status = Literal["ok", "failed"]

INPUT = "input.toml"
RESULTS = "results.json"
RUN_LOG = "fcoord-run.log"


class RunFailed(RuntimeError):
    """A run did not produce results; the message says why (and where its log is)."""


class ResumeMismatch(ValueError):
    """A finished run in the output directory was made from a different scenario."""


@dataclass(frozen=True, slots=True)
class RunRecord:
    spec: RunSpec
    status: Status
    results: dict[str, Any] | None
    error: str
    log: str  # the run's log file (relative to the experiment directory)
    resumed: bool
    wall_s: float


class SubprocessRunner:
    """Runs one scenario as ``python -m deploy.cli run`` and returns its results.json."""

    def __init__(
        self,
        hosting: str = "processes",
        wall_limit_s: float = 3600.0,
        scan_cache: Path | None = None,
    ) -> None:
        if hosting not in ("processes", "tasks"):
            raise ValueError(f"hosting must be 'processes' or 'tasks', got {hosting!r}")
        if not wall_limit_s > 0:
            raise ValueError(f"wall_limit_s must be > 0, got {wall_limit_s}")
        self.hosting = hosting
        self.wall_limit_s = wall_limit_s
        self.scan_cache = scan_cache
        self._live: dict[int, Callable[[], None]] = {}  # pid: how to kill its group
        self._lock = threading.Lock()

    def command(self, toml: Path, seed: int, out_dir: Path) -> list[str]:
        return [
            sys.executable, "-m", "deploy.cli", "run", str(toml), "--seed", str(seed),
            "--hosting", self.hosting, "--out", str(out_dir), "--quiet",
            # No map.png per run: importing matplotlib costs ~0.5 s of each run's ~10 s;
            # `fcoord run RUN/input.toml --seed S` redraws any run exactly.
            "--no-map",
            # No run.mcap either (~1 MB and ~0.5 s of CPU each); the same command redraws
            # and records any run exactly.
            "--no-record",
            *(("--scan-cache", str(self.scan_cache)) if self.scan_cache else ()),
        ]  # fmt: skip

    def __call__(self, scenario: Scenario, seed: int, out_dir: Path) -> dict[str, Any]:
        out_dir.mkdir(parents=True, exist_ok=True)
        toml = out_dir / INPUT
        if not toml.is_file():
            toml.write_text(scenario_to_toml(scenario), encoding="utf-8")
        log_path = out_dir / RUN_LOG
        rc = self._launch(self.command(toml, seed, out_dir), log_path)
        if rc is None:
            raise RunFailed(
                f"no result within {self.wall_limit_s:.0f} wall seconds (killed); "
                f"see {log_path}"
            )
        if rc != 0:
            # paths in the message relative to the experiment directory (it is committed)
            last = _last_line(log_path).replace(f"{out_dir.parent.parent}/", "")
            raise RunFailed(f"fcoord run exited with code {rc}: {last}")
        results = out_dir / RESULTS
        if not results.is_file():
            raise RunFailed(f"fcoord run exited 0 but wrote no {RESULTS}; see {log_path}")
        data = json.loads(results.read_text(encoding="utf-8"))
        if not isinstance(data, dict):
            raise RunFailed(f"{results} is not a JSON object")
        return data

    def _start(self, argv: list[str], log_path: Path) -> subprocess.Popen[bytes] | Forked:
        """Start ``argv`` with its output in ``log_path``, in its own process group."""
        with log_path.open("wb") as log:
            return subprocess.Popen(
                argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                start_new_session=True,
            )  # fmt: skip

    def _launch(self, argv: list[str], log_path: Path) -> int | None:
        """Run ``argv`` (:meth:`_start`); its exit code, or None when it was killed, with
        its process group, at the wall limit."""
        proc = self._start(argv, log_path)

        def kill() -> None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                proc.kill()
            proc.wait()

        with self._lock:
            self._live[proc.pid] = kill
        try:
            try:
                rc = proc.wait(timeout=self.wall_limit_s)
            except subprocess.TimeoutExpired:  # (Popen; a Forked child returns None)
                rc = None
            if rc is None:
                kill()
            return rc
        finally:
            with self._lock:
                self._live.pop(proc.pid, None)

    def terminate_all(self) -> None:
        """Kill every run still going (and its robots: each run has its own process group)."""
        with self._lock:
            live = list(self._live.values())
        for kill in live:
            kill()


class ForkRunner(SubprocessRunner):
    """:class:`SubprocessRunner` whose runs are forked (:mod:`deploy.forking`) from a server
    that has imported everything a run needs, instead of each starting Python afresh (the
    imports were 1–1.5 s of each Table 1 run's 5–8).  A run is still its own process and
    process group, with its own log, exit code and wall limit.  ``entry``
    (``module:function``, called with the command's arguments after ``-m deploy.cli``,
    returning the exit code) is what a child runs."""

    def __init__(self, hosting: str = "processes", wall_limit_s: float = 3600.0,
                 scan_cache: Path | None = None, entry: str = "deploy.cli:main") -> None:
        super().__init__(hosting, wall_limit_s, scan_cache)
        self.entry = entry

    def _start(self, argv: list[str], log_path: Path) -> subprocess.Popen[bytes] | Forked:
        if argv[1:3] == ["-m", "deploy.cli"]:
            argv = argv[3:]
        return Forked(self.entry, argv, log_path, new_session=True)


def _last_line(path: Path) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
        lines = [ln for ln in text.splitlines() if ln.strip()]
    except OSError:
        return f"(no log at {path})"
    return lines[-1].strip() if lines else f"(empty log {path})"


# --- progress -----------------------------------------------------------------------------------
class Progress:
    """A plain-text progress bar with ETA on ``stream`` (redrawn in place on a terminal,
    one line per finished run otherwise), for callers that pass a stream; the CLI draws
    :class:`deploy.progress.RunBar` instead.  ETA = elapsed ÷ runs finished in this session
    (resumed ones excluded) × runs left: with ``--jobs`` in parallel that is the measured
    throughput, not the time of one run."""

    def __init__(self, total: int, stream: TextIO | None, width: int = 30) -> None:
        self.total = total
        self.stream = stream
        self.width = width
        self.done = 0
        self.failed = 0
        self.resumed = 0
        self.t0 = time.monotonic()
        self.tty = bool(stream is not None and hasattr(stream, "isatty") and stream.isatty())

    def eta_s(self) -> float | None:
        return eta_s(self.done, self.resumed, self.total, time.monotonic() - self.t0)

    def line(self, last: RunRecord | None = None) -> str:
        frac = self.done / self.total if self.total else 1.0
        fill = round(frac * self.width)
        eta = self.eta_s()
        text = (
            f"[{'#' * fill}{'.' * (self.width - fill)}] {self.done}/{self.total} "
            f"({100 * frac:3.0f} %)  failed {self.failed}  resumed {self.resumed}  "
            f"elapsed {hms(time.monotonic() - self.t0)}  ETA {'?' if eta is None else hms(eta)}"
        )
        if last is not None and not self.tty:
            text += f"  {last.spec.run_id} {last.status}"
        return text

    def update(self, rec: RunRecord) -> None:
        self.done += 1
        self.failed += rec.status == "failed"
        self.resumed += rec.resumed
        if self.stream is None:
            return
        if self.tty:
            self.stream.write("\r" + self.line() + "  ")
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(self.line(rec) + "\n")
        self.stream.flush()


# --- the executor -------------------------------------------------------------------------------
def run_dir(out: Path, spec: RunSpec) -> Path:
    return out / "runs" / spec.run_id


def _finished(out: Path, spec: RunSpec) -> dict[str, Any] | None:
    """The results of a finished run of this very scenario, else None."""
    d = run_dir(out, spec)
    res = d / RESULTS
    if not res.is_file():
        return None
    toml = d / INPUT
    if toml.is_file():
        try:
            previous = load_scenario(toml)
        except ScenarioError as exc:
            raise ResumeMismatch(f"{toml}: {exc}") from None
        if previous != spec.scenario:
            raise ResumeMismatch(
                f"{d} was run with a different scenario than this experiment asks for "
                f"(another --world-size, --timeout-scale or code version?); use a new --out"
            )
    try:
        data = json.loads(res.read_text(encoding="utf-8"))
    except ValueError:
        return None
    return data if isinstance(data, dict) else None


def _one(spec: RunSpec, out: Path, runner: Runner) -> RunRecord:
    d = run_dir(out, spec)
    if d.exists():  # a crashed or interrupted earlier attempt: start clean
        shutil.rmtree(d)
    d.mkdir(parents=True)
    (d / INPUT).write_text(scenario_to_toml(spec.scenario), encoding="utf-8")
    log = str((d / RUN_LOG).relative_to(out))
    t0 = time.monotonic()
    try:
        results = runner(spec.scenario, spec.seed, d)
        if not isinstance(results, dict):
            raise RunFailed(f"the runner returned {type(results).__name__}, not a dict")
        if not (d / RESULTS).is_file():
            (d / RESULTS).write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    except Exception as exc:  # a crashed run is data: record it, go on
        msg = f"{type(exc).__name__}: {exc}".replace("\n", " ")
        (d / "error.txt").write_text(msg + "\n", encoding="utf-8")
        return RunRecord(spec, "failed", None, msg, log, False, time.monotonic() - t0)
    return RunRecord(spec, "ok", results, "", log, False, time.monotonic() - t0)


def execute(
    specs: Sequence[RunSpec],
    out: Path,
    runner: Runner,
    *,
    jobs: int = 1,
    resume: bool = False,
    progress: TextIO | None = None,
    on_interrupt: Callable[[], None] | None = None,
    on_record: Callable[[RunRecord], None] | None = None,
) -> list[RunRecord]:
    """Run ``specs`` (``jobs`` at a time) into ``out/runs/<id>``; records in ``specs`` order.

    With ``resume``, a run whose ``results.json`` exists (for the same scenario) is not run
    again.  A run that raises is recorded as ``failed`` with its message and log path.
    ``progress`` gets a plain-text bar; ``on_record`` is called with each record as it
    comes (resumed ones first), e.g. a :class:`deploy.progress.RunBar`'s.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    ids = [s.run_id for s in specs]
    if len(set(ids)) != len(ids):
        raise ValueError("run ids must be distinct")
    (out / "runs").mkdir(parents=True, exist_ok=True)
    bar = Progress(len(specs), progress)
    records: dict[str, RunRecord] = {}
    todo: list[RunSpec] = []
    for spec in specs:
        done = _finished(out, spec) if resume else None
        if done is not None:
            log = str((run_dir(out, spec) / RUN_LOG).relative_to(out))
            rec = RunRecord(spec, "ok", done, "", log, True, 0.0)
            records[spec.run_id] = rec
            bar.update(rec)
            if on_record is not None:
                on_record(rec)
        else:
            todo.append(spec)
    pool = ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="fcoord-exp")
    try:
        pending: set[Future[RunRecord]] = {pool.submit(_one, s, out, runner) for s in todo}
        while pending:
            finished, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            for fut in finished:
                rec = fut.result()
                records[rec.spec.run_id] = rec
                bar.update(rec)
                if on_record is not None:
                    on_record(rec)
    except KeyboardInterrupt:
        for fut in pending:
            fut.cancel()
        if on_interrupt is not None:
            on_interrupt()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return [records[i] for i in ids]
