"""The Sim core: motion never into obstacles or robots, terrain, faults, events, scans, clock."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.worldsim.helpers import grid_world, min_clearance, open_world
from worldsim.generate import generate_world
from worldsim.robots import (
    Command,
    CommandError,
    EventKind,
    FollowPath,
    Pose,
    RobotSpec,
    Scan,
    SetVelocity,
    Stop,
)
from worldsim.sim import Sim, SimConfig


def test_follow_path_takes_distance_over_speed() -> None:
    sim = Sim(open_world(100))
    sim.add_robot(RobotSpec("a", speed_mps=0.5), Pose(2.0, 2.0))
    assert not sim.moving("a")
    sim.command("a", FollowPath(((5.0, 2.0), (5.0, 6.0))))
    assert sim.moving("a") == sim.state("a").moving is True
    res = sim.advance_until(100.0, until_event=True)
    assert not sim.moving("a")
    assert [e.kind for e in res.events] == [EventKind.PATH_DONE]
    assert res.events[0].time == pytest.approx(7.0 / 0.5)
    assert sim.now == res.events[0].time
    p = sim.pose("a")
    assert (p.x, p.y) == pytest.approx((5.0, 6.0)) and p.theta == pytest.approx(math.pi / 2)
    tr = sim.trail_array("a")
    assert tr[0, 0] == 0.0 and tr[-1, 0] == pytest.approx(14.0)
    assert np.all(np.diff(tr[:, 0]) > 0)
    assert len(sim.trail("a")) == tr.shape[0]


def test_bog_slows_wheeled_not_tracked() -> None:
    for bog in (False, True):
        sim = Sim(open_world(60, bog=bog), SimConfig(bog_factor=0.3))
        sim.add_robot(RobotSpec("w", speed_mps=0.5, drive="wheeled"), Pose(1.0, 1.0))
        sim.add_robot(RobotSpec("t", speed_mps=0.5, drive="tracked"), Pose(1.0, 3.0))
        sim.command("w", FollowPath(((3.0, 1.0),)))
        sim.command("t", FollowPath(((3.0, 3.0),)))
        ev = {e.robot: e.time for e in sim.advance_until(100.0).events}
        assert ev["t"] == pytest.approx(4.0)
        assert ev["w"] == pytest.approx(4.0 / 0.3 if bog else 4.0)


def test_degrade_and_heal_mid_path() -> None:
    sim = Sim(open_world(100))
    sim.add_robot(RobotSpec("a", speed_mps=1.0), Pose(1.0, 1.0))
    sim.command("a", FollowPath(((7.0, 1.0),)))
    sim.advance(2.0)  # 2 m done
    sim.degrade("a", 0.25)  # next 1 m takes 4 s
    sim.advance(4.0)
    assert sim.pose("a").x == pytest.approx(4.0)
    sim.degrade("a", 1.0)
    ev = sim.advance_until(100.0, until_event=True).events
    assert ev[0].time == pytest.approx(6.0 + 3.0)
    with pytest.raises(ValueError, match="degrade"):
        sim.degrade("a", 1.5)


def test_drive_fault_stalls_without_event_and_resumes() -> None:
    sim = Sim(open_world(100))
    sim.add_robot(RobotSpec("a", speed_mps=1.0), Pose(1.0, 1.0))
    sim.command("a", FollowPath(((5.0, 1.0),)))
    sim.advance(1.0)
    sim.drive_fault("a")
    stalled = sim.pose("a")
    assert sim.advance(10.0) == ()
    assert sim.pose("a") == stalled and not sim.state("a").moving
    sim.drive_fault("a", failed=False)
    ev = sim.advance_until(100.0, until_event=True).events
    assert ev[0].kind is EventKind.PATH_DONE and ev[0].time == pytest.approx(14.0)


def test_sensor_fault_scans_nothing_and_sees_nothing() -> None:
    sim = Sim(open_world(100))
    sim.add_robot(RobotSpec("a"), Pose(5.0, 5.0))
    sim.sensor_fault("a")
    s = sim.scan("a")
    assert s.empty and s.cells_seen[0].size == 0 and s.pose == Pose(5.0, 5.0)
    assert sim.coverage().seen_m2 == 0.0
    assert sim.state("a").sensor_ok is False
    sim.sensor_fault("a", failed=False)
    assert not sim.scan("a").empty and sim.coverage().seen_m2 > 0


def test_killed_robot_never_moves_and_blocks_others() -> None:
    sim = Sim(open_world(100))
    sim.add_robot(RobotSpec("dead"), Pose(5.0, 2.0))
    sim.add_robot(RobotSpec("live", speed_mps=1.0), Pose(1.0, 2.0))
    sim.command("dead", FollowPath(((9.0, 2.0),)))
    sim.kill("dead")
    sim.command("live", FollowPath(((9.0, 2.0),)))
    ev = sim.advance_until(50.0).events
    assert [(e.robot, e.kind, e.reason) for e in ev] == [("live", EventKind.PATH_BLOCKED, "robot")]
    assert sim.pose("dead") == Pose(5.0, 2.0)
    assert not sim.moving("dead") and not sim.moving("nobody")
    assert math.dist((sim.pose("live").x, 2.0), (5.0, 2.0)) >= 0.4
    assert len(sim.trail_array("dead")) == 1
    for cmd in (Stop(), Scan(), FollowPath(((1.0, 1.0),)), SetVelocity(1.0, 0.0)):
        with pytest.raises(CommandError, match="dead"):
            sim.command("dead", cmd)
    for fault in (sim.kill, sim.sensor_fault, sim.drive_fault):
        with pytest.raises(CommandError):
            fault("dead")


def test_path_through_a_wall_is_blocked_short_of_it() -> None:
    rows = ["." * 40 for _ in range(20)]
    rows = [r[:20] + "#" + r[21:] for r in rows]  # wall at x in [2.0, 2.1)
    w = grid_world(rows, start=(0.5, 0.5))
    sim = Sim(w)
    sim.add_robot(RobotSpec("a", radius_m=0.2), Pose(0.5, 1.0))
    sim.command("a", FollowPath(((3.5, 1.0),)))
    ev = sim.advance_until(100.0, until_event=True).events
    assert ev[0].kind is EventKind.PATH_BLOCKED and ev[0].reason == "obstacle"
    p = sim.pose("a")
    assert 2.0 - 0.2 - 0.06 <= p.x <= 2.0 - 0.2 + 1e-9
    assert min_clearance(w, p.x, p.y) >= 0.2 - 1e-9


def test_set_velocity_runs_to_the_edge() -> None:
    sim = Sim(open_world(50))
    sim.add_robot(RobotSpec("a", speed_mps=0.5, radius_m=0.2), Pose(1.0, 1.0))
    sim.command("a", SetVelocity(2.0, 0.0))  # capped at 0.5 m/s
    ev = sim.advance_until(100.0, until_event=True).events
    assert ev[0].kind is EventKind.PATH_BLOCKED and ev[0].reason == "edge"
    assert 5.0 - 0.2 - 0.06 <= sim.pose("a").x <= 5.0 - 0.2
    assert ev[0].time == pytest.approx((sim.pose("a").x - 1.0) / 0.5)
    sim.command("a", SetVelocity(0.0, 0.0))
    assert not sim.state("a").moving


def test_stop_and_zero_length_paths() -> None:
    sim = Sim(open_world(50))
    sim.add_robot(RobotSpec("a"), Pose(1.0, 1.0))
    sim.command("a", FollowPath(((1.0, 1.0),)))
    ev = sim.advance(0.0)
    assert [(e.kind, e.time) for e in ev] == [(EventKind.PATH_DONE, 0.0)]
    sim.command("a", FollowPath(((3.0, 1.0),)))
    sim.advance(1.0)
    sim.command("a", Stop())
    here = sim.pose("a")
    assert sim.advance(5.0) == () and sim.pose("a") == here


def test_refused_commands_and_unknown_robots() -> None:
    sim = Sim(open_world(50))
    sim.add_robot(RobotSpec("a"), Pose(1.0, 1.0))
    bad: list[Command] = [
        FollowPath(()),
        FollowPath(((math.inf, 1.0),)),
        FollowPath(((1.0, 99.0),)),
        FollowPath(((2.0, 2.0),), speed_mps=0.0),
        SetVelocity(math.nan, 0.0),
    ]
    for cmd in bad:
        with pytest.raises(CommandError) as err:
            sim.command("a", cmd)
        assert err.value.robot == "a" and err.value.reason
    with pytest.raises(CommandError, match="unknown robot"):
        sim.command("zz", Stop())
    with pytest.raises(CommandError):
        sim.step({"a": FollowPath(((2.0, 2.0),)), "zz": Stop()}, 1.0)
    assert sim.now == 0.0 and not sim.state("a").moving  # all or nothing
    with pytest.raises(ValueError, match="already"):
        sim.add_robot(RobotSpec("a"))
    with pytest.raises(ValueError, match="not clear"):
        sim.add_robot(RobotSpec("b"), Pose(0.05, 0.05))
    with pytest.raises(ValueError, match="overlaps"):
        sim.add_robot(RobotSpec("b"), Pose(1.2, 1.0))


def test_advance_until_scans_on_the_sim_clock() -> None:
    sim = Sim(open_world(100))
    sim.add_robot(RobotSpec("a", speed_mps=1.0), Pose(1.0, 1.0))
    sim.add_robot(RobotSpec("b"), Pose(8.0, 8.0))
    sim.sensor_fault("b")
    sim.command("a", FollowPath(((6.0, 1.0),)))
    res = sim.advance_until(1.0, scan_period=0.25)
    assert len(res.scans) == 8
    assert [s.time for s in res.scans.for_robot("a")] == pytest.approx([0.25, 0.5, 0.75, 1.0])
    assert [s.pose.x for s in res.scans.for_robot("a")] == pytest.approx([1.25, 1.5, 1.75, 2.0])
    assert all(s.empty for s in res.scans.for_robot("b"))
    assert res.scans[0].n_rays == RobotSpec("a").ray_offsets().size
    only_a = sim.advance_until(2.0, scan_period=0.5, scanners=["a"])
    assert [s.robot for s in only_a.scans] == ["a", "a"]


def test_step_is_parallel_env_like() -> None:
    sim = Sim(open_world(100))
    sim.add_robot(RobotSpec("a", speed_mps=1.0), Pose(1.0, 1.0))
    sim.add_robot(RobotSpec("b", speed_mps=1.0), Pose(1.0, 5.0))
    out = sim.step({"a": [FollowPath(((3.0, 1.0),)), Scan()], "b": Scan()}, 1.0)
    assert out.now == 1.0 and set(out.scans) == {"a", "b"}
    assert out.scans["a"].time == 1.0 and out.scans["a"].pose.x == pytest.approx(2.0)


def test_slicing_time_does_not_change_the_trajectory() -> None:
    def run(dts: list[float]) -> Pose:
        sim = Sim(generate_world(size_m=9.6, obstacle_density=0.0, bog_fraction=0.2, seed=1))
        sim.add_robot(RobotSpec("a"), Pose(1.0, 1.0))
        sim.command("a", FollowPath(((8.0, 1.5), (8.0, 8.0), (2.0, 7.0))))
        for dt in dts:
            sim.advance(dt)
        return sim.pose("a")

    one = run([20.0])
    many = run([0.1] * 200)
    assert one.x == pytest.approx(many.x, abs=1e-9) and one.y == pytest.approx(many.y, abs=1e-9)


def test_scan_coverage_in_open_space() -> None:
    sim = Sim(open_world(200))
    spec = RobotSpec("a", sensor_range_m=3.0, fov_rad=2 * math.pi, angular_step_rad=0.002)
    sim.add_robot(spec, Pose(10.0, 10.0))
    s = sim.scan("a")
    assert s.n_rays == round(2 * math.pi / 0.002)
    assert np.allclose(s.ranges, 3.0) and not s.hit.any()
    assert sim.coverage().seen_m2 == pytest.approx(math.pi * 9.0, rel=0.05)
    assert sim.coverage().fraction == pytest.approx(math.pi * 9.0 / 400.0, rel=0.05)


def test_range_noise_is_seeded() -> None:
    def ranges(seed: int) -> np.ndarray:
        sim = Sim(open_world(100), SimConfig(range_noise_std_m=0.05), seed=seed)
        sim.add_robot(RobotSpec("a", sensor_range_m=2.0), Pose(5.0, 5.0))
        return sim.scan("a").ranges

    a, b, c = ranges(1), ranges(1), ranges(2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert 0.0 < float(np.std(a)) < 0.1 and a.max() <= 2.0


def test_remove_and_reset() -> None:
    sim = Sim(open_world(50))
    sim.add_robot(RobotSpec("a"))
    sim.scan("a")
    sim.remove_robot("a")
    assert sim.robots == () and sim.coverage().seen_m2 > 0
    with pytest.raises(CommandError):
        sim.remove_robot("a")
    sim.reset(3)
    assert sim.now == 0.0 and sim.coverage().seen_m2 == 0.0 and sim.seed == 3


waypoints = st.lists(st.tuples(st.floats(0.0, 6.4), st.floats(0.0, 6.4)), min_size=1, max_size=4)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    density=st.sampled_from([0.05, 0.1, 0.2]),
    paths=st.lists(waypoints, min_size=2, max_size=3),
    radius=st.floats(0.05, 0.35),
    dt=st.sampled_from([0.3, 1.0, 7.0]),
)
def test_motion_never_enters_obstacles_or_other_robots(
    seed: int, density: float, paths: list[list[tuple[float, float]]], radius: float, dt: float
) -> None:
    w = generate_world(size_m=6.4, obstacle_density=density, bog_fraction=0.05, seed=seed)
    sim = Sim(w)
    names = []
    for i in range(len(paths)):
        try:
            sim.add_robot(RobotSpec(f"r{i}", speed_mps=0.8, radius_m=radius))
        except ValueError:
            break  # no room left
        names.append(f"r{i}")
    for n, pts in zip(names, paths, strict=False):
        sim.command(n, FollowPath(tuple(pts)))
    for _ in range(6):
        sim.advance(dt)
    r_eff = max(radius, 0.075)
    trails = {n: sim.trail_array(n) for n in names}
    for n, tr in trails.items():
        for _t, x, y, _th in tr:
            assert min_clearance(w, x, y) >= r_eff - 1e-9, (n, x, y)
    # bodies never overlap at any recorded time
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            ta, tb = trails[a], trails[b]
            times = np.union1d(ta[:, 0], tb[:, 0])
            ax = np.interp(times, ta[:, 0], ta[:, 1])
            ay = np.interp(times, ta[:, 0], ta[:, 2])
            bx = np.interp(times, tb[:, 0], tb[:, 1])
            by = np.interp(times, tb[:, 0], tb[:, 2])
            assert np.all(np.hypot(ax - bx, ay - by) >= 2 * r_eff - 1e-9)


@settings(max_examples=25, deadline=None)
@given(
    cmds=st.lists(
        st.one_of(
            st.builds(lambda x, y: FollowPath(((x, y),)), st.floats(0.5, 9.5), st.floats(0.5, 9.5)),
            st.builds(SetVelocity, st.floats(-1, 1), st.floats(-1, 1)),
            st.just(Stop()),
        ),
        max_size=6,
    ),
    when=st.floats(0.0, 5.0),
)
def test_a_killed_robot_never_moves_again(cmds: list[object], when: float) -> None:
    sim = Sim(open_world(100))
    sim.add_robot(RobotSpec("a", speed_mps=1.0), Pose(5.0, 5.0))
    sim.command("a", FollowPath(((9.0, 9.0),)))
    sim.advance(when)
    sim.kill("a")
    dead = sim.pose("a")
    n_trail = sim.trail_array("a").shape[0]
    for c in cmds:
        with pytest.raises(CommandError):
            sim.command("a", c)  # type: ignore[arg-type]
        sim.advance(1.0)
    sim.advance_until(sim.now + 30.0, scan_period=1.0)
    assert sim.pose("a") == dead
    assert sim.trail_array("a").shape[0] == n_trail
    assert "a" not in sim.agents and "a" in sim.robots


def test_may_meet_is_the_box_bound_pair_by_pair() -> None:
    """The compiled bound of the physics chunk against the plain formula: two bodies may
    meet when the boxes around their positions are closer than the sum of their reaches
    (random chunks of 1–8 bodies, with boxes near the threshold, and exact touching)."""
    from worldsim.kernels import may_meet

    def plain(px: np.ndarray, py: np.ndarray, reach: np.ndarray) -> bool:
        x0, x1, y0, y1 = px.min(0), px.max(0), py.min(0), py.max(0)
        for i in range(px.shape[1]):
            for j in range(i + 1, px.shape[1]):
                sx = max(x0[j] - x1[i], x0[i] - x1[j], 0.0)
                sy = max(y0[j] - y1[i], y0[i] - y1[j], 0.0)
                if sx * sx + sy * sy < (reach[i] + reach[j]) ** 2:
                    return True
        return False

    rng = np.random.default_rng(11)
    answers = set()
    for _ in range(3000):
        n, k = int(rng.integers(1, 9)), int(rng.integers(1, 30))
        start = rng.uniform(0, 6, size=(1, n))
        px = np.ascontiguousarray(start + np.cumsum(rng.normal(0, 0.02, (k, n)), axis=0))
        py = np.ascontiguousarray(rng.uniform(0, 6, size=(1, n))
                                  + np.cumsum(rng.normal(0, 0.02, (k, n)), axis=0))
        reach = rng.uniform(0.1, 0.6, n)
        want = plain(px, py, reach)
        assert may_meet(px, py, reach) is want
        answers.add(want)
    assert answers == {True, False}
    # exactly touching boxes are not closer than the reach: the strict "<" of the bound
    px = np.array([[0.0, 1.0]])
    assert not may_meet(px, np.zeros((1, 2)), np.array([0.5, 0.5]))
    assert may_meet(px, np.zeros((1, 2)), np.array([0.5, 0.5 + 1e-12]))


def test_time_grid_is_the_merged_ticks_scans_and_end() -> None:
    """The compiled chunk time grid against the numpy expression it replaced: ticks inside
    (now, t_end), scan times up to the chunk's limit (clipped), the limit; equal times once,
    a scan point if any copy is a scan (random nows, ends and scan times, some on ticks,
    some past the end, full and partial chunks)."""
    from worldsim.kernels import time_grid

    eps = 1e-12

    def plain(now: float, t_end: float, dt: float, k0: int, k1: int, max_chunk: int,
              scan_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        ticks = np.arange(k0, k1 + 1, dtype=np.float64) * dt
        ticks = ticks[(ticks > now + eps) & (ticks < t_end - eps)]
        full = ticks.size == max_chunk
        limit = float(ticks[-1]) if full else t_end
        sc = scan_times[(scan_times > now + eps) & (scan_times <= limit + eps)]
        sc = np.minimum(sc, limit)
        if sc.size == 0:
            grid = ticks if full else np.append(ticks, limit)
            return grid, np.zeros(grid.size, dtype=np.bool_)
        times = np.concatenate([ticks, sc, [limit]])
        scan = np.concatenate([np.zeros(ticks.size, np.bool_), np.ones(sc.size, np.bool_),
                               np.zeros(1, np.bool_)])  # fmt: skip
        order = np.argsort(times, kind="stable")
        times, scan = times[order], scan[order]
        new = np.ones(times.size, dtype=np.bool_)
        new[1:] = times[1:] != times[:-1]
        group = np.cumsum(new) - 1
        is_scan = np.zeros(int(group[-1]) + 1, dtype=np.bool_)
        is_scan[group[scan]] = True
        return times[new], is_scan

    rng = np.random.default_rng(17)
    kinds = set()
    for _ in range(3000):
        dt = float(rng.choice([0.01, 0.02, 0.05]))
        now = float(rng.integers(0, 5000)) * dt * float(rng.choice([1.0, 1.0, 0.37]))
        t_end = now + float(rng.uniform(0.0, 6.0))
        max_chunk = int(rng.integers(2, 300))
        k0 = math.floor(now / dt + 1e-9) + 1
        k1 = min(k0 + max_chunk - 1, math.ceil(t_end / dt))
        period = float(rng.choice([0.1, 0.05, 0.3]))
        first = math.floor(now / period) * period
        scans = first + period * np.arange(int(rng.integers(0, 80)), dtype=np.float64)
        grid, is_scan = time_grid(now, t_end, dt, k0, k1, max_chunk, eps, scans)
        want_grid, want_scan = plain(now, t_end, dt, k0, k1, max_chunk, scans)
        assert np.array_equal(grid, want_grid) and np.array_equal(is_scan, want_scan)
        kinds.add((grid.size == max_chunk, bool(is_scan.any())))
    assert kinds == {(True, True), (True, False), (False, True), (False, False)}
