"""CpuProbe (protocol.runtime.load): when a standby may step its replica without taking CPU
from anyone — read from injected clocks, and /proc/stat parsed from a file."""

from __future__ import annotations

from pathlib import Path

from protocol.runtime.load import CpuProbe, machine_times


class Clocks:
    """Wall, own-process CPU and machine (idle, total) seconds, advanced by hand."""

    def __init__(self, machine: bool = True) -> None:
        self.t = 0.0
        self.cpu = 0.0
        self.idle = 0.0
        self.total = 0.0
        self.has_machine = machine

    def advance(self, dt: float, own: float, idle_cores: float, cores: int = 2) -> None:
        self.t += dt
        self.cpu += own * dt
        self.idle += idle_cores * dt
        self.total += cores * dt

    def probe(self, cores: int = 2) -> CpuProbe:
        return CpuProbe(wall=lambda: self.t, own=lambda: self.cpu,
                        machine=lambda: (self.idle, self.total) if self.has_machine else None,
                        cores=cores)  # fmt: skip


def test_the_first_look_only_starts_a_window() -> None:
    c = Clocks()
    p = c.probe()
    assert not p.spare()
    c.advance(0.05, own=0.0, idle_cores=2.0)
    assert p.spare()


def test_busy_own_process_or_busy_machine_is_no_spare_cpu() -> None:
    c = Clocks()
    p = c.probe()
    p.spare()
    c.advance(0.05, own=0.9, idle_cores=1.0)  # our thread busy (robots hosted here)
    assert not p.spare()
    c.advance(0.05, own=0.1, idle_cores=0.2)  # we are quiet, the other processes are not
    assert not p.spare()
    c.advance(0.05, own=0.1, idle_cores=0.8)  # quiet, and most of a core free
    assert p.spare()
    c.advance(0.0, own=0.0, idle_cores=0.0)  # no wall time passed: nothing to judge
    assert not p.spare()


def test_without_machine_figures_our_own_process_decides() -> None:
    c = Clocks(machine=False)
    p = c.probe()
    p.spare()
    c.advance(0.05, own=0.1, idle_cores=0.0)
    assert p.spare()
    c.advance(0.05, own=0.7, idle_cores=0.0)
    assert not p.spare()


def test_reset_starts_the_window_after_our_own_work() -> None:
    c = Clocks()
    p = c.probe()
    p.spare()
    c.advance(0.05, own=1.0, idle_cores=1.0)  # our own drain
    p.reset()
    c.advance(0.05, own=0.0, idle_cores=2.0)
    assert p.spare()


def test_machine_times_reads_the_cpu_line_and_says_none_without_it(tmp_path: Path) -> None:
    stat = tmp_path / "stat"
    stat.write_text("cpu  100 0 50 800 50 0 0 0 0 0\ncpu0 50 0 25 400 25 0 0 0 0 0\n")
    got = machine_times(stat)
    assert got is not None
    idle, total = got
    assert idle / total == (800 + 50) / 1000
    assert machine_times(tmp_path / "missing") is None
    stat.write_text("intr 1 2 3\n")
    assert machine_times(stat) is None
    stat.write_text("cpu  a b c d e\n")
    assert machine_times(stat) is None
