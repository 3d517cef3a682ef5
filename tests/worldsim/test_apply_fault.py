"""Sim.apply_fault: the named fault models the server and harnesses dispatch through."""

from __future__ import annotations

import pytest

from worldsim.generate import generate_world
from worldsim.robots import RobotSpec
from worldsim.sim import Sim


def test_apply_fault_by_name_and_clear() -> None:
    sim = Sim(generate_world(size_m=4.0, obstacle_density=0.0, bog_fraction=0.0, seed=1))
    sim.add_robot(RobotSpec("r"))
    sim.apply_fault("r", "degrade", 0.5)
    sim.apply_fault("r", "sensor")
    sim.apply_fault("r", "drive")
    st = sim.state("r")
    assert (st.degrade, st.sensor_ok, st.drive_ok) == (0.5, False, False)
    sim.apply_fault("r", "clear")
    st = sim.state("r")
    assert (st.degrade, st.sensor_ok, st.drive_ok) == (1.0, True, True)
    sim.apply_fault("r", "kill")
    assert not sim.state("r").alive
    with pytest.raises(ValueError, match="unknown fault 'melt'"):
        sim.apply_fault("r", "melt")
