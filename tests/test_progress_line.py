"""``fcoord run`` / ``fcoord demo``: the progress on standard error, on a terminal and in a log."""

from __future__ import annotations

import io

from deploy.cmd_run import ProgressLine


def status(t: float, cov: float | None = 0.5, bp: bool = False) -> dict[str, object]:
    return {"sim_time_s": t, "coverage": cov, "failures": 1, "reallocations": 2,
            "at_breakpoint": bp}  # fmt: skip


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_in_a_log_a_line_each_period_and_at_each_breakpoint() -> None:
    out = io.StringIO()
    show = ProgressLine(out, every_s=50.0)
    for t in (0.0, 10.0, 49.5, 50.0, 60.0, 120.0, 130.0):
        show(status(t))
    show(status(140.0, bp=True))  # a scripted failure's moment: shown though early
    show(status(145.0))
    show.end()
    lines = out.getvalue().split("\n")
    assert "\r" not in out.getvalue()
    assert lines[-1] == ""  # every line ended, no blank line added by end()
    times = [float(x.split()[1]) for x in lines[:-1]]
    assert times == [0.0, 50.0, 120.0, 140.0]
    assert lines[0] == "  sim      0.0 s   explored  50.0 %   failures 1   reallocations 2"


def test_on_a_terminal_one_line_redrawn_in_place() -> None:
    out = Tty()
    show = ProgressLine(out)
    show(status(1.0))
    show(status(2.0, cov=None))
    show.end()
    text = out.getvalue()
    assert text.count("\r") == 2 and text.endswith("\n") and text.count("\n") == 1
    assert "explored    ?" in text  # the area is not known yet: said so, not made up
