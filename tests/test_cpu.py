"""The per-process CPU account of ``fcoord bench team`` (deploy.cpu): the window arithmetic
on hand-made samples, and the sampler on a real child process that burns a known amount."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from deploy import cpu
from deploy.argtypes import cpu_list
from deploy.cpu import Sample

MS = 1_000_000  # ns


def _samples() -> list[Sample]:
    # pid 10: thread 10 runs 1 ms per ms throughout; thread 11 starts at t=20 ms and ends
    # after t=30 (its last reading kept); pid 20 appears at t=20 ms
    return [
        Sample(0 * MS, {10: {10: (0, 0)}}),
        Sample(10 * MS, {10: {10: (10 * MS, 2 * MS)}}),
        Sample(20 * MS, {10: {10: (20 * MS, 4 * MS), 11: (0, 0)}, 20: {20: (0, 0)}}),
        Sample(30 * MS, {10: {10: (30 * MS, 6 * MS), 11: (5 * MS, 0)}, 20: {20: (3 * MS, MS)}}),
        Sample(40 * MS, {10: {10: (40 * MS, 8 * MS)}, 20: {20: (6 * MS, 2 * MS)}}),
    ]


def test_a_window_is_interpolated_between_the_samples_around_its_ends() -> None:
    use = cpu.window_use(_samples(), 5 * MS, 35 * MS)
    run, wait = use[10]
    # thread 10: 30 ms of its steady 1 ms per ms; thread 11: all its 5 ms, which it kept
    assert run == pytest.approx(0.030 + 0.005)
    assert wait == pytest.approx(0.006)
    run, wait = use[20]  # not seen before t=20 ms: counted from zero; 4.5 ms by t=35
    assert run == pytest.approx(0.0045) and wait == pytest.approx(0.0015)


def test_a_window_past_the_samples_takes_the_last_reading() -> None:
    use = cpu.window_use(_samples(), 0, 99 * MS)
    assert use[10][0] == pytest.approx(0.045) and use[20][0] == pytest.approx(0.006)


def test_the_summary_names_the_processes_and_the_bound_the_cores_set() -> None:
    use = {1: (0.5, 0.1), 2: (0.3, 0.4), 3: (0.2, 0.0)}
    s = cpu.summary(use, {1: "world", 2: "router"}, window_s=1.0, sim_s=500.0, cores=2)
    assert s["core_s"] == {"world": 0.5, "router": 0.3, "other": 0.2}
    assert s["waiting_for_core_s"] == {"world": 0.1, "router": 0.4, "other": 0.0}
    assert s["total_core_s"] == 1.0 and s["busy_cores"] == 1.0
    # 1 core-second of work on 2 cores takes at least 0.5 s: at most 1 000 sim s per wall s
    assert s["cores_bound_sim_s_per_wall_s"] == 1000.0


def test_the_window_is_the_supersteps_in_the_trace() -> None:
    points = {("w_release", 1, ""): 100, ("w_tick", 1, "d1"): 150, ("w_cmds", 1, ""): 300,
              ("w_release", 2, ""): 400, ("w_cmds", 2, ""): 700}  # fmt: skip
    assert cpu.trace_window(points) == (100, 700)
    assert cpu.trace_window({("w_tick", 1, "d1"): 150}) is None


@pytest.mark.skipif(not cpu.available(), reason="this kernel has no per-thread schedstat")
def test_descendants_are_the_tree_below_the_root_breadth_first(tmp_path: Path) -> None:
    # a made-up /proc: 1 -> 5 -> (7, 9), 9 -> 12; 3 is another tree, and a comm holding
    # spaces and parentheses does not shift the parent's field
    tree = {1: (0, "init"), 3: (1, "other"), 5: (1, "bench"), 7: (5, "router"),
            9: (5, "fork) (server"), 12: (9, "d1"), 20: (3, "elsewhere")}
    for pid, (ppid, comm) in tree.items():
        (tmp_path / str(pid)).mkdir()
        (tmp_path / str(pid) / "stat").write_text(f"{pid} ({comm}) S {ppid} 0 0\n")
    (tmp_path / "self").mkdir()  # not a process directory: skipped
    assert cpu.descendants(5, proc=str(tmp_path)) == {5: 1, 7: 5, 9: 5, 12: 9}
    order = list(cpu.descendants(5, proc=str(tmp_path)))  # (siblings in listing order)
    assert order[0] == 5 and order[-1] == 12  # each parent before its children


def _python_child(code: str) -> subprocess.Popen[str]:
    """``python -c code`` with its stdin and stdout piped (text)."""
    child = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)  # fmt: skip
    assert child.stdin is not None and child.stdout is not None
    return child


def test_the_sampler_measures_a_child_burning_a_known_amount(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    burn = ("import sys, time\n"
            f"log = open({str(logs / 'burner.log')!r}, 'w')\n"
            "sys.stdin.readline()\n"  # started: burn when told
            "end = time.thread_time() + 0.3\n"
            "while time.thread_time() < end: pass\n"
            "print('done', flush=True)\n"
            "sys.stdin.readline()\n")  # fmt: skip
    child = _python_child(burn)
    assert child.stdin is not None and child.stdout is not None
    sampler = cpu.CpuSampler(logs=logs, period=0.05).start()
    try:
        time.sleep(0.3)  # the child's start-up (imports) ends well before this
        t0 = time.monotonic_ns()
        child.stdin.write("go\n")
        child.stdin.flush()
        assert child.stdout.readline() == "done\n"
        t1 = time.monotonic_ns()
        time.sleep(0.1)
    finally:
        sampler.stop()
        child.communicate("bye\n", timeout=10)
    assert sampler.labels[child.pid] == "burner" and sampler.labels[os.getpid()] == "bench"
    use = cpu.window_use(sampler.samples, t0, t1)
    assert use[child.pid][0] == pytest.approx(0.3, abs=0.06)
    # the bench's own process did next to nothing meanwhile (its sampler is left out)
    assert use[os.getpid()][0] < 0.1
    assert sampler.sampler_cpu_s > 0


def test_cpu_lists_parse_as_taskset_takes_them() -> None:
    allowed = sorted(os.sched_getaffinity(0))
    first = allowed[0]
    assert cpu_list(str(first)) == {first}
    assert cpu_list(",".join(map(str, allowed))) == set(allowed)
    if len(allowed) > 1 and allowed[1] == first + 1:
        assert cpu_list(f"{first}-{first + 1}") == {first, first + 1}
    for bad, says in (("x", "expected CPU numbers"), ("1-0", "not a CPU range"),
                      ("-1", "expected CPU numbers"),
                      (str(max(allowed) + 1), "is not one this process may use")):  # fmt: skip
        with pytest.raises(argparse.ArgumentTypeError, match=says):
            cpu_list(bad)



def test_threads_are_zenohs_by_the_names_its_runtime_gives_them() -> None:
    for name in ("rx-0", "tx-12", "net-1", "acc-0", "app-3"):
        assert cpu.thread_kind(name) == "zenoh", name
    for name in ("python3", "fcoord", "rx-", "rx-0a", "mx-0", "ThreadPoolExecu"):
        assert cpu.thread_kind(name) == "python", name


def test_the_split_by_thread_sums_each_process_by_kind() -> None:
    # pid 10: thread 10 is Python, thread 11 Zenoh's; pid 20's only thread was never named
    kinds = {(10, 10): "python", (10, 11): "zenoh"}
    by = cpu.use_by_kind(cpu.thread_use(_samples(), 5 * MS, 35 * MS), kinds)
    assert by[10]["python"] == pytest.approx(0.030)
    assert by[10]["zenoh"] == pytest.approx(0.005)
    assert by[20] == {"python": pytest.approx(0.0045)}
    s = cpu.summary(cpu.window_use(_samples(), 5 * MS, 35 * MS), {10: "world"}, 1.0, 500.0, 2,
                    by)  # fmt: skip
    split = s["core_s_by_thread"]
    assert split == {"world": {"python": 0.03, "zenoh": 0.005}, "other": {"python": 0.004},
                     "all": {"python": 0.034, "zenoh": 0.005}}  # fmt: skip


@pytest.mark.skipif(not cpu.available(), reason="this kernel has no per-thread schedstat")
def test_the_sampler_names_the_threads_of_a_zenoh_session(tmp_path: Path) -> None:
    # a real child with a Zenoh session open (peer mode, listening on 127.0.0.1 only):
    # Zenoh's runtime threads are put down as zenoh, the main thread as python
    code = ("import sys, zenoh\n"
            "from protocol.runtime.session import zenoh_config\n"
            "s = zenoh.open(zenoh_config('peer', listen=('tcp/127.0.0.1:0',)))\n"
            "print('open', flush=True)\n"
            "sys.stdin.readline()\n")  # fmt: skip
    child = _python_child(code)
    assert child.stdout is not None
    sampler = cpu.CpuSampler(logs=tmp_path, period=0.05)
    try:
        assert child.stdout.readline() == "open\n"
        sampler.sample()
    finally:
        child.communicate("bye\n", timeout=10)
    kinds = {tid: k for (pid, tid), k in sampler.kinds.items() if pid == child.pid}
    assert kinds[child.pid] == "python"  # the main thread's tid is the pid
    assert "zenoh" in kinds.values()
