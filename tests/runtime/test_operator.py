"""Which grandmother's answer `fcoord status` shows (deploy.operator.speaking_table)."""

from __future__ import annotations

from deploy.operator import speaking_table
from protocol.messages import HealthTable


def table(sender: str, term: int, role: str) -> HealthTable:
    return HealthTable(sender=sender, sim_time=0.0, entries=(), term=term, role=role)  # type: ignore[arg-type]


def test_the_active_manager_of_the_newest_epoch_speaks() -> None:
    stale = table("gm", 1, "active")  # hung, resumed, not yet told
    new = table("gm2", 2, "active")
    standby = table("gm3", 2, "standby")
    assert speaking_table([stale, standby, new]) is new
    assert speaking_table([standby, table("gm4", 0, "candidate")]) is standby  # none active
    assert speaking_table([]) is None
