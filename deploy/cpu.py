"""Where a run's CPU goes, process by process, and what the machine's cores allow.

``fcoord bench team`` asks how fast the team can go.  The trace points (:mod:`deploy.hops`)
say where one superstep's wall time goes along its chain; this says how much work the whole
run is for the machine.  A sampler thread in the bench's own process reads, every
``period`` seconds, each thread's ``/proc/<pid>/task/<tid>/schedstat`` for every process
descended from it (the router, the fork server's robots and world, the bench itself): the
nanoseconds the thread has run on a core, and the nanoseconds it was runnable but waiting
for one.  Both counters only grow, so the use over a window (the supersteps, from the
trace) is each thread's difference, interpolated linearly at the window's two ends between
the samples around them; a thread that ends keeps its last reading.

The bound: the run's processes need ``core_s`` seconds of CPU; a machine with ``cores``
cores cannot do them in less than ``core_s / cores`` of wall, so the team cannot go faster
than ``sim_s / (core_s / cores)`` sim seconds per wall second however its hops are
arranged, unless the work itself shrinks.  (Part of the work grows with the wall time, the
pulses and Zenoh's own timers, so the bound is slightly above what a faster run could
reach.)

Each thread is also put down as Zenoh's or Python's, by the name Zenoh's runtime gives
its threads (``rx-0``, ``tx-0``, ``net-0``, ``acc-0``, ``app-0``; Python 3.11 names no
thread of its own at the OS): what a process's routing and transport cost beside its
Python.  On two cores, 24 Dec: the router's 0.75 core-s all Zenoh's, the world's 2.26 of
which 1.94 Python, a robot's Zenoh threads 0.1–0.38 core-s (docs/results/kernels.md).

Reading ``/proc`` costs a few microseconds a file; at 5 Hz over a dozen processes of eight
to ten threads (and the process list, to find them) the sampler used 0.04 s of one core
in a 3-second team run.  Its own thread is left out of the bench process's account and
reported on its own.
"""

from __future__ import annotations

import os
import re
import threading
import time
from bisect import bisect_left
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

Counters = dict[int, tuple[int, int]]
"""Per thread id: (ns run on a core, ns runnable and waiting for a core)."""
ThreadUse = dict[tuple[int, int], tuple[float, float]]
"""Per (pid, tid): (CPU seconds, seconds waiting for a core) over a window."""

ZENOH_THREAD = re.compile(r"(rx|tx|net|acc|app)-\d+")
"""The names Zenoh's runtime gives its worker threads (one pool per kind, numbered)."""


def thread_kind(comm: str) -> str:
    """``zenoh`` for a thread of Zenoh's runtime (by its name), else ``python``."""
    return "zenoh" if ZENOH_THREAD.fullmatch(comm) else "python"


def thread_comm(pid: int, tid: int, proc: str = "/proc") -> str | None:
    """The OS name of thread ``tid`` of ``pid`` (``/proc/<pid>/task/<tid>/comm``)."""
    try:
        return _read(f"{proc}/{pid}/task/{tid}/comm").decode("utf-8", "replace").strip()
    except OSError:
        return None


def available() -> bool:
    """Whether this machine has per-thread schedstat (Linux with schedstats in /proc)."""
    return os.path.isfile(f"/proc/self/task/{threading.get_native_id()}/schedstat")


def _read(path: str) -> bytes:
    fd = os.open(path, os.O_RDONLY)  # (plain os calls: a third of pathlib's cost here)
    try:
        return os.read(fd, 4096)
    finally:
        os.close(fd)


def read_threads(pid: int, proc: str = "/proc") -> Counters:
    """Every thread of ``pid`` and its two counters (empty if the process is gone)."""
    out: Counters = {}
    task = f"{proc}/{pid}/task"
    try:
        tids = os.listdir(task)
    except OSError:
        return out
    for tid in tids:
        try:
            run_ns, wait_ns, _ = _read(f"{task}/{tid}/schedstat").split()
        except (OSError, ValueError):
            continue  # the thread ended between the listing and the read
        out[int(tid)] = (int(run_ns), int(wait_ns))
    return out


def _ppid(stat: bytes) -> int:
    """The parent's pid in a ``/proc/<pid>/stat`` line, ``pid (comm) state ppid ...``
    (``comm`` may hold spaces and parentheses: the last ``)`` ends it)."""
    return int(stat[stat.rindex(b")") + 2 :].split()[1])


def descendants(root: int, proc: str = "/proc") -> dict[int, int]:
    """``root`` and every process below it, breadth first, each with its parent's pid (from
    each process's ``stat``)."""
    parent: dict[int, int] = {}
    children: dict[int, list[int]] = {}
    for entry in os.listdir(proc):
        if not entry.isdigit():
            continue
        try:
            stat = _read(f"{proc}/{entry}/stat")
        except OSError:
            continue
        pid, ppid = int(entry), _ppid(stat)
        parent[pid] = ppid
        children.setdefault(ppid, []).append(pid)
    found = [root]
    for pid in found:  # grows as children are found: breadth first
        found.extend(children.get(pid, ()))
    return {pid: parent.get(pid, 0) for pid in found}


def label_of(pid: int, parent: int, root: int, logs: Path | None,
             proc: str = "/proc") -> str | None:  # fmt: skip
    """A readable name for ``pid`` (whose parent is ``parent``): ``bench`` for ``root``,
    ``router``, a robot's or the world's name from the log file it writes under ``logs``,
    or None while unknown (a forked process opens its log a moment after it starts)."""
    if pid == root:
        return "bench"
    try:
        cmd = _read(f"{proc}/{pid}/cmdline").split(b"\0")
    except OSError:
        return None
    if b"deploy.router" in cmd:
        return "router"
    if logs is not None:
        try:
            fds = os.listdir(f"{proc}/{pid}/fd")
        except OSError:
            fds = []
        for fd in fds:
            try:
                target = Path(os.readlink(f"{proc}/{pid}/fd/{fd}"))
            except OSError:
                continue
            if target.parent == logs and target.suffix == ".log":
                return target.stem
    if any(b"resource_tracker" in c for c in cmd):
        return "resource-tracker"
    if parent == root and any(b"multiprocessing.forkserver" in c for c in cmd):
        return "fork-server"  # (its robots, its children, share its command line)
    return None


@dataclass
class Sample:
    ns: int  # CLOCK_MONOTONIC, as the trace points
    threads: dict[int, Counters]  # per pid


@dataclass
class CpuSampler:
    """Samples the process tree under ``root`` in a thread until :meth:`stop`."""

    root: int = field(default_factory=os.getpid)
    logs: Path | None = None
    period: float = 0.2
    samples: list[Sample] = field(default_factory=list)
    labels: dict[int, str] = field(default_factory=dict)
    kinds: dict[tuple[int, int], str] = field(default_factory=dict)  # (pid, tid) → kind
    sampler_cpu_s: float = 0.0
    _tid: int = 0
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def sample(self) -> None:
        pids = descendants(self.root)
        for pid, parent in pids.items():
            if pid not in self.labels:
                name = label_of(pid, parent, self.root, self.logs)
                if name is not None:
                    self.labels[pid] = name
        threads = {pid: read_threads(pid) for pid in pids}
        for pid, counters in threads.items():
            for tid in counters:
                if (pid, tid) not in self.kinds:
                    comm = thread_comm(pid, tid)  # (a thread is named as it starts)
                    if comm is not None:
                        self.kinds[(pid, tid)] = thread_kind(comm)
        if self._tid and self.root in threads:
            threads[self.root].pop(self._tid, None)  # not the sampler's own work
        self.samples.append(Sample(time.monotonic_ns(), threads))

    def _loop(self) -> None:
        self._tid = threading.get_native_id()
        while True:
            self.sample()
            if self._stop.wait(self.period):
                break
        self.sample()
        self.sampler_cpu_s = time.thread_time()

    def start(self) -> CpuSampler:
        self._thread = threading.Thread(target=self._loop, name="cpu-sampler", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


def _at(samples: list[Sample], times: list[int], ns: int, pid: int,
        tid: int) -> tuple[float, float]:  # fmt: skip
    """The thread's counters at ``ns``, interpolated between the samples around it
    (``times``: theirs; a thread not yet seen counts 0, one that ended keeps its last
    reading)."""
    i = bisect_left(times, ns)

    def value(k: int) -> tuple[int, int]:
        for j in range(k, -1, -1):  # its latest reading at or before sample k
            got = samples[j].threads.get(pid, {}).get(tid)
            if got is not None:
                return got
        return (0, 0)

    if i == 0 or i >= len(samples):
        r, w = value(min(i, len(samples) - 1))
        return float(r), float(w)
    (r0, w0), (r1, w1) = value(i - 1), value(i)
    f = (ns - times[i - 1]) / (times[i] - times[i - 1]) if times[i] > times[i - 1] else 1.0
    return r0 + f * (r1 - r0), w0 + f * (w1 - w0)


def thread_use(samples: list[Sample], start_ns: int, end_ns: int) -> ThreadUse:
    """Per (pid, tid), (CPU seconds, seconds waiting for a core) between ``start_ns`` and
    ``end_ns``."""
    times = [s.ns for s in samples]
    threads: set[tuple[int, int]] = set()
    for s in samples:
        for pid, counters in s.threads.items():
            threads.update((pid, tid) for tid in counters)
    out: ThreadUse = {}
    for pid, tid in threads:
        r0, w0 = _at(samples, times, start_ns, pid, tid)
        r1, w1 = _at(samples, times, end_ns, pid, tid)
        out[(pid, tid)] = ((r1 - r0) / 1e9, (w1 - w0) / 1e9)
    return out


def by_process(threads: ThreadUse) -> dict[int, tuple[float, float]]:
    """Per pid, :func:`thread_use`'s figures summed over its threads."""
    out: dict[int, tuple[float, float]] = {}
    for (pid, _), (run, wait) in threads.items():
        r, w = out.get(pid, (0.0, 0.0))
        out[pid] = (r + run, w + wait)
    return out


def window_use(samples: list[Sample], start_ns: int, end_ns: int) -> dict[int, tuple[float, float]]:
    """Per pid, (CPU seconds, seconds waiting for a core) between ``start_ns`` and
    ``end_ns``, summed over its threads."""
    return by_process(thread_use(samples, start_ns, end_ns))


def use_by_kind(threads: ThreadUse,
                kinds: Mapping[tuple[int, int], str]) -> dict[int, dict[str, float]]:  # fmt: skip
    """Per pid, the CPU seconds of :func:`thread_use` per kind of thread
    (:func:`thread_kind`; a thread whose name was never read is ``python``)."""
    out: dict[int, dict[str, float]] = {}
    for (pid, tid), (run, _) in threads.items():
        kind = kinds.get((pid, tid), "python")
        per = out.setdefault(pid, {})
        per[kind] = per.get(kind, 0.0) + run
    return out


def summary(use: Mapping[int, tuple[float, float]], labels: Mapping[int, str],
            window_s: float, sim_s: float, cores: int,
            by_kind: Mapping[int, Mapping[str, float]] | None = None,
            ) -> dict[str, object]:  # fmt: skip
    """The JSON block ``fcoord bench team`` prints: per process (by label; unnamed ones are
    ``other``), the totals, the bound the cores set, and (given ``by_kind``, from
    :func:`use_by_kind`) each process's CPU split between its Python and Zenoh's threads."""
    core_s: dict[str, float] = {}
    waiting_s: dict[str, float] = {}
    for pid, (run, wait) in use.items():
        name = labels.get(pid, "other")
        core_s[name] = core_s.get(name, 0.0) + run
        waiting_s[name] = waiting_s.get(name, 0.0) + wait
    total = sum(core_s.values())
    return {
        "cores": cores,
        "window_s": round(window_s, 3),
        "core_s": {k: round(v, 3) for k, v in sorted(core_s.items())},
        "waiting_for_core_s": {k: round(v, 3) for k, v in sorted(waiting_s.items())},
        "total_core_s": round(total, 3),
        "busy_cores": round(total / window_s, 2) if window_s > 0 else None,
        # no arrangement of the hops can do this much work faster on this many cores
        "cores_bound_sim_s_per_wall_s": round(sim_s * cores / total, 1) if total > 0 else None,
        **({"core_s_by_thread": _by_kind(by_kind, labels)} if by_kind is not None else {}),
    }


def _by_kind(by_kind: Mapping[int, Mapping[str, float]],
             labels: Mapping[int, str]) -> dict[str, dict[str, float]]:  # fmt: skip
    """Per label (``other`` for the unnamed), CPU seconds per kind of thread, and the
    kinds' totals under ``all``."""
    named: dict[str, dict[str, float]] = {}
    for pid, kinds in by_kind.items():
        per = named.setdefault(labels.get(pid, "other"), {})
        for kind, s in kinds.items():
            per[kind] = per.get(kind, 0.0) + s
    totals: dict[str, float] = {}
    for kinds in named.values():
        for kind, s in kinds.items():
            totals[kind] = totals.get(kind, 0.0) + s
    named["all"] = totals
    return {name: {k: round(v, 3) for k, v in sorted(kinds.items())}
            for name, kinds in sorted(named.items())}


def trace_window(points: Mapping[tuple[str, int, str], int]) -> tuple[int, int] | None:
    """The supersteps' span in a run's trace points (:func:`deploy.hops.read_points`):
    from the first ``w_release`` to the last ``w_cmds`` (None if there is neither)."""
    starts = [ns for (name, _, _), ns in points.items() if name == "w_release"]
    ends = [ns for (name, _, _), ns in points.items() if name == "w_cmds"]
    return (min(starts), max(ends)) if starts and ends else None
