"""The ``fcoord`` parser: a command line imports only the module that owns its command, and
the tables saying which module that is match what the modules register."""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys

import pytest

from deploy.cli import BENCHES, COMMAND_MODULES, COMMANDS, _modules_for, build_parser


def _registered(module: str) -> tuple[set[str], set[str]]:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    bench_sub = sub.add_parser("bench").add_subparsers(dest="bench")
    importlib.import_module(module).register(sub, bench_sub)
    return set(sub.choices) - {"bench"}, set(bench_sub.choices)


def test_the_tables_name_the_module_that_registers_each_command() -> None:
    commands: dict[str, str] = {}
    benches: dict[str, str] = {}
    for module in COMMAND_MODULES:
        names, bench_names = _registered(module)
        commands.update(dict.fromkeys(names, module))
        benches.update(dict.fromkeys(bench_names, module))
    assert commands == COMMANDS
    assert benches == BENCHES


@pytest.mark.parametrize(("argv", "modules"), [
    (["run", "x.toml"], ("deploy.cmd_run",)),
    (["bench", "team", "--json"], ("deploy.cmd_run",)),
    (["bench", "world"], ("deploy.cmd_world",)),
    (["--help"], COMMAND_MODULES),
    ([], COMMAND_MODULES),
    (["bench"], COMMAND_MODULES),
    (["bench", "--help"], COMMAND_MODULES),
    (["nosuch"], COMMAND_MODULES),
])  # fmt: skip
def test_a_command_line_loads_its_owner_only(argv: list[str], modules: tuple[str, ...]) -> None:
    assert _modules_for(argv) == modules


def test_the_whole_parser_lists_every_command() -> None:
    text = build_parser().format_help()
    for name in COMMANDS:
        assert name in text


def test_fcoord_run_does_not_import_the_other_commands() -> None:
    code = ("import sys; from deploy.cli import build_parser, _modules_for; "
            "build_parser(_modules_for(['run', 'x'])); "
            "print(sorted(m for m in sys.modules if m.startswith('deploy.cmd_') "
            "or m == 'matplotlib'))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout  # fmt: skip
    assert out.strip() == "['deploy.cmd_run']"
