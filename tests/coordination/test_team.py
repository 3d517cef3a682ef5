"""The team file: parsing, error messages that name the field path, manager selection."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.coordination.team import (
    TeamConfigError,
    default_team_path,
    load_default_team,
    load_team,
    parse_team,
    select_manager,
)

MINIMAL = """
[[tasks]]
name = "t"
[[robots]]
name = "a"
tier = "mother"
"""


def test_default_team_is_the_papers_exploration_team() -> None:
    team = load_default_team()
    assert default_team_path().is_file()
    assert [t.name for t in team.tasks] == ["planner", "explorer"]
    assert team.task("planner").quantity == 1
    assert team.task("explorer").quantity == 3
    tiers = {r.name: r.tier for r in team.robots}
    assert tiers["gm"] == "grandmother"
    assert {n for n, t in tiers.items() if t == "mother"} == {"m1", "m2"}
    assert {n for n, t in tiers.items() if t == "daughter"} == {f"d{i}" for i in range(1, 7)}
    assert team.robot("d6").drive == "tracked"
    assert "gm" not in {r.name for r in team.workers}
    for r in team.workers:
        if r.tier == "daughter":
            assert 0.2 <= r.speed <= 0.4
            assert 3.0 <= r.laser_range <= 5.0
    assert team.devolution.max_tasks_per_robot == 2
    assert select_manager(team) == "gm"


def test_physical_accessors() -> None:
    d1 = load_default_team().robot("d1")
    assert d1.speed == 0.4  # act.base_performance, m/s
    assert d1.laser_range == 5.0  # sense.laser, metres
    assert d1.map_cells == 256 * 1024  # proc.memory KiB, one byte per cell


def test_minimal_team_gets_defaults() -> None:
    team = parse_team(MINIMAL)
    assert team.devolution.w_td == -0.1
    assert team.devolution.type_weights == {"proc": 1.0, "comm": 1.0, "sense": 1.0, "act": 1.0}
    assert team.robots[0].capabilities.get("act", "base_performance") == 0.0
    assert team.robots[0].capabilities.get("sense", "sonar") == 0.0


@pytest.mark.parametrize(
    ("text", "path", "what"),
    [
        (
            MINIMAL + '[[robots]]\nname="b"\ntier="daughter"\n[[robots]]\nname="c"\n'
            'tier="daughter"\ncapabilities.act = { base_performance = -0.3 }\n',
            "robots[2].capabilities.act.base_performance",
            "greater than or equal to 0",
        ),
        (MINIMAL + '[[robots]]\nname="b"\ntier="aunt"\n', "robots[1].tier", "grandmother"),
        (MINIMAL + '[[robots]]\nname="b"\ntier="mother"\ndrive="legs"\n', "robots[1].drive",
         "wheeled"),
        (MINIMAL + '[[robots]]\ntier="mother"\n', "robots[1].name", "missing"),
        (
            MINIMAL + '[[robots]]\nname="b"\ntier="mother"\ncapabilities.proc = { cpu = 3 }\n',
            "robots[1].capabilities.proc.cpu",
            "unknown field",
        ),
        ("[devolution]\nmax_tasks_per_robot = 0\n", "devolution.max_tasks_per_robot",
         "greater than or equal to 1"),
        ("[devolution]\ntype_weights = { proc = 1, smell = 2 }\n", "devolution.type_weights.smell",
         "'proc'"),
        ('[[tasks]]\nname = "t"\nquantity = "three"\n', "tasks[0].quantity", "integer"),
        ('[[tasks]]\nname = "t"\n[tasks.requires.sense]\nlaser = "far"\n',
         "tasks[0].requires.sense.laser", "number"),
        ('[[tasks]]\nname = "t"\nachievement_weights.smell = { x = 1 }\n',
         "tasks[0].achievement_weights.smell", "'plan'"),
        ("[monitoring]\ntes_threshold = 0.6\notes_threshold = 0.5\n", "monitoring",
         "must not exceed"),
        (MINIMAL + '[[robots]]\nname="a"\ntier="mother"\n', "<top level>", "duplicate robot"),
    ],
)
def test_errors_name_file_field_path_and_fault(text: str, path: str, what: str) -> None:
    with pytest.raises(TeamConfigError) as info:
        parse_team(text, source="team.toml")
    message = str(info.value)
    assert message.startswith("team.toml: ")
    assert f": {path}: " in message
    assert what in message


def test_bad_toml_and_missing_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[devolution\n", encoding="utf-8")
    with pytest.raises(TeamConfigError, match=r"bad\.toml: invalid TOML"):
        load_team(bad)
    with pytest.raises(TeamConfigError, match=r"nope\.toml: cannot read"):
        load_team(tmp_path / "nope.toml")
    assert isinstance(TeamConfigError("x"), ValueError)


def test_a_text_is_parsed_once_and_a_faulty_one_fails_every_time() -> None:
    """The agents of one process share the parse of their team file (a frozen model); a
    file that fails fails on each read, with its own source named."""
    first = parse_team(MINIMAL, source="a.toml")
    assert parse_team(MINIMAL, source="a.toml") is first
    other = parse_team(MINIMAL, source="b.toml")
    assert other == first
    with pytest.raises(ValueError, match="frozen"):
        first.robots[0].name = "z"  # type: ignore[misc]
    bad = MINIMAL + '[[robots]]\nname="b"\ntier="aunt"\n'
    for source in ("c.toml", "c.toml", "d.toml"):
        with pytest.raises(TeamConfigError, match=rf"^{source[0]}\.toml: robots\[1\]\.tier"):
            parse_team(bad, source=source)


def test_select_manager_prefers_grandmother_then_value_then_name() -> None:
    base = """
[manager]
requires.proc = { benchmark = 10 }
weights.proc = { benchmark = 1.0 }
"""
    robots = """
[[robots]]
name = "{name}"
tier = "{tier}"
capabilities.proc = {{ benchmark = {b} }}
"""
    def team(*rs: tuple[str, str, int]) -> str:
        return base + "".join(robots.format(name=n, tier=t, b=b) for n, t, b in rs)

    # A grandmother wins over a stronger mother.
    assert select_manager(parse_team(team(("m", "mother", 90), ("g", "grandmother", 20)))) == "g"
    # Among grandmothers, higher value: 30/10 = 3 > 20/10 = 2.
    assert select_manager(parse_team(team(("g1", "grandmother", 20), ("g2", "grandmother", 30)))) \
        == "g2"
    # Ties by name.
    assert select_manager(parse_team(team(("gb", "grandmother", 20), ("ga", "grandmother", 20)))) \
        == "ga"
    # An incapable grandmother falls back to a capable mother.
    assert select_manager(parse_team(team(("g", "grandmother", 5), ("m", "mother", 12)))) == "m"
    with pytest.raises(TeamConfigError, match=r"no robot can be the manager.*proc.benchmark ≥ 10"):
        select_manager(parse_team(team(("g", "grandmother", 5))))


def test_mail_keys_are_declared_ahead_for_everyone_only_in_small_teams() -> None:
    """n² publishers do not scale (500 robots declared 250 000): past EARLY_PEERS_UPTO a
    robot declares ahead only its mail to the manager-capable robots."""
    from agents.coordination.team import EARLY_PEERS_UPTO
    from deploy.cmd_runtime import _bench_team

    small = load_default_team()
    assert small.early_peers_of("d1") == small.peers_of("d1")
    big = parse_team(_bench_team(EARLY_PEERS_UPTO + 1))
    assert len(big.robots) > EARLY_PEERS_UPTO
    worker = big.workers[0].name
    managers = tuple(r.name for r in big.robots if r.tier == "grandmother")
    assert big.early_peers_of(worker) == managers
    assert big.early_peers_of(managers[0]) == ()
