"""Integration fixtures: real processes over real Zenoh on 127.0.0.1."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import AsyncIterator
from pathlib import Path

import pytest

from deploy.launcher import Deployment, DeployOptions

SMALL_TEAM = """
[manager]
requires.proc = { benchmark = 50 }
weights.proc = { benchmark = 1.0 }

[[tasks]]
name = "explorer"
quantity = 2
requires.sense = { laser = 1.0 }

[[robots]]
name = "gm"
tier = "grandmother"
capabilities.proc = { benchmark = 100 }

[[robots]]
name = "m1"
tier = "mother"
capabilities.proc = { benchmark = 20 }
capabilities.sense = { laser = 4.0 }
""" + "".join(
    f"""
[[robots]]
name = "d{i}"
tier = "daughter"
capabilities.sense = {{ laser = 4.0 }}
"""
    for i in range(1, 4)
)
ROBOTS = ("gm", "m1", "d1", "d2", "d3")


T_M = 10.0


def small_scenario(
    failures: str = "", tr: bool = True, ts: bool = True, timeout: float = 3000, size: float = 9.6
) -> str:
    return f"""
name = "small"
seed = 3
[world]
size_m = {size}
cell_size = 0.1
obstacles = 0.05
bog = 0.0
[team]
quantities = {{ explorer = 2 }}
[run]
timeout_s = {timeout}
[feedback]
tr_feedback = {str(tr).lower()}
task_score_feedback = {str(ts).lower()}
period_s = {T_M}
{failures}
"""


@pytest.fixture
def small_team(tmp_path: Path) -> Path:
    path = tmp_path / "small_team.toml"
    path.write_text(SMALL_TEAM, encoding="utf-8")
    return path


@pytest.fixture
async def deployment(tmp_path: Path, small_team: Path) -> AsyncIterator[Deployment]:
    run = tmp_path / "run"
    async with Deployment(DeployOptions(run_dir=run, team_path=small_team)) as d:
        yield d


@pytest.fixture
async def insecure_deployment(tmp_path: Path, small_team: Path) -> AsyncIterator[Deployment]:
    """Without credentials and access control: garbage from outside reaches the agents,
    whose own defences a test then checks (the router would drop most of it first)."""
    run = tmp_path / "run"
    async with Deployment(DeployOptions(run_dir=run, team_path=small_team, secure=False)) as d:
        yield d


def cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Run ``fcoord ARGS…`` as a separate process, as a user would."""
    return subprocess.run(
        [sys.executable, "-m", "deploy.cli", *args], capture_output=True, text=True,
        timeout=timeout,
    )


def reap(proc: subprocess.Popen[str]) -> None:
    """Make sure a CLI subprocess a test started is gone and its pipe closed."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()
