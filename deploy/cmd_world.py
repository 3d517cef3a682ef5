"""``fcoord world generate|info``, ``fcoord bench world`` and ``fcoord bench kernels``.

``fcoord world generate --obstacles 0.10 --bog 0.05 --seed 7 --out DIR [--size 38.4 --cell 0.1]``
writes ``DIR/world.pgm``, ``DIR/world.bog.pgm``, ``DIR/world.yaml`` (ROS map_server) and
``DIR/world.png``.  ``fcoord world info PATH [--json]`` describes a ``.yaml``/``.map`` world
(or a directory holding ``world.yaml``), or a recorded map: a run's ``run.mcap`` (its final
map) or its ``global_map.yaml`` — the world such a map makes (known free cells free, unknown
and occupied blocked, as ``fcoord run --world`` would explore it) and the map's own shares of
known, free, occupied and unknown cells.  ``fcoord bench world [--json] [--quick]`` prints
the core's ray-casting and physics throughput as one JSON object.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from deploy.cli import CliError
from worldsim.files import load_world, save_world
from worldsim.formats import MapFormatError
from worldsim.generate import generate_world
from worldsim.world import World


def register(sub: Any, bench_sub: Any) -> None:
    """Add ``world generate`` / ``world info`` to ``sub`` and ``world`` to ``bench_sub``."""
    w = sub.add_parser("world", help="generate and inspect worlds")
    wsub = w.add_subparsers(dest="world_command", metavar="WORLD_COMMAND", required=True)

    g = wsub.add_parser("generate", help="generate a random world (PGM + YAML + PNG)")
    g.add_argument("--obstacles", type=float, default=0.10, help="obstacle density, 0..0.9")
    g.add_argument("--bog", type=float, default=0.05, help="bog fraction, 0..0.9")
    g.add_argument("--seed", type=int, default=0, help="random seed")
    g.add_argument("--size", type=float, default=38.4, help="side of the square world, m")
    g.add_argument("--cell", type=float, default=0.1, help="cell size, m")
    g.add_argument("--out", type=Path, required=True, help="output directory")
    g.add_argument("--json", action="store_true", help="print the world's info as JSON")
    g.set_defaults(func=_run_generate)

    i = wsub.add_parser(
        "info",
        help="describe a world file (.yaml, .map, a recorded run.mcap or a directory)",
        description="Describe a world: a .map, a map_server .yaml (a generated world, or a "
        "run's global_map.yaml), a recorded run.mcap (its final map), or a directory holding "
        "world.yaml.  For a team's map (a recording or a map with unknown cells) also the "
        "shares of known, free, occupied and unknown cells; as a world, unknown cells are "
        "blocked.",
    )
    i.add_argument("path", type=Path,
                   help="world .yaml / .map / run.mcap, or a directory with world.yaml")
    i.add_argument("--cell", type=float, default=0.1, help="cell size for .map files, m")
    i.add_argument("--json", action="store_true", help="print one JSON object")
    i.set_defaults(func=_run_info)

    b = bench_sub.add_parser("world", help="ray casting and physics throughput of worldsim")
    b.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    b.add_argument("--quick", action="store_true", help="short runs (for smoke tests)")
    b.add_argument("--seed", type=int, default=0, help="world seed")
    b.set_defaults(func=_run_bench)
    k = bench_sub.add_parser(
        "kernels",
        help="the compiled kernels against an older checkout (CPU ms per call)",
        description="Time the hot kernels (coverage goal, A*, occupancy update, scan table, "
        "physics with and without seen cells) on this tree and, with --before, on an older "
        "checkout, and print one JSON object: per kernel before, after and the speed-up.",
    )
    k.add_argument("--before", type=Path, metavar="DIR",
                   help="a checkout of the older code (e.g. git worktree add --detach DIR main)")
    k.add_argument("--json", action="store_true", help="print JSON (the default)")
    k.set_defaults(func=_run_bench_kernels)


@dataclass(frozen=True, slots=True)
class GenerateConfig:
    """Validated ``world generate`` arguments (fractions 0..1, metres)."""

    obstacles: float
    bog: float
    seed: int
    size_m: float
    cell_m: float
    out: Path


def world_info(world: World, path: Path | None = None) -> dict[str, Any]:
    """The figures ``world info`` prints (areas in m², percentages of all cells)."""
    return {
        "path": str(path) if path is not None else None,
        "width_m": round(world.width_m, 6),
        "height_m": round(world.height_m, 6),
        "rows": world.rows,
        "cols": world.cols,
        "cell_size_m": world.cell_size,
        "obstacle_pct": round(100.0 * world.obstacle_fraction, 4),
        "bog_pct": round(100.0 * world.bog_fraction, 4),
        "free_area_m2": round(world.free_area_m2, 4),
        "explorable_area_m2": round(world.explorable_area_m2, 4),
        "start": [round(world.start[0], 6), round(world.start[1], 6)],
    }


def _print_info(info: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(info, sort_keys=True))
        return
    print(f"world        {info['path']}")
    print(f"size         {info['width_m']} m x {info['height_m']} m "
          f"({info['cols']} x {info['rows']} cells of {info['cell_size_m']} m)")  # fmt: skip
    print(f"obstacles    {info['obstacle_pct']:.2f} %")
    print(f"bog          {info['bog_pct']:.2f} %")
    print(f"free area    {info['free_area_m2']:.2f} m²")
    print(f"explorable   {info['explorable_area_m2']:.2f} m²")
    print(f"start        ({info['start'][0]}, {info['start'][1]}) m")
    m = info.get("map")
    if m is not None:
        at = f" at {m['sim_time_s']:.1f} sim s" if "sim_time_s" in m else ""
        print(f"team's map   {m['source']}{at}: known {m['known_pct']:.2f} % (free "
              f"{m['free_pct']:.2f} %, occupied {m['occupied_pct']:.2f} %), unknown "
              f"{m['unknown_pct']:.2f} % (blocked as a world)")  # fmt: skip


def generate(config: GenerateConfig) -> tuple[World, Path]:
    """Generate and save a world; return it and the YAML path."""
    if config.out.exists() and not config.out.is_dir():
        raise CliError(f"--out {config.out} exists and is not a directory")
    try:
        world = generate_world(
            size_m=config.size_m,
            cell_size=config.cell_m,
            obstacle_density=config.obstacles,
            bog_fraction=config.bog,
            seed=config.seed,
        )
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    try:
        config.out.mkdir(parents=True, exist_ok=True)
        saved = save_world(world, config.out)
    except OSError as exc:
        raise CliError(f"cannot write {config.out}: {exc}") from exc
    return world, saved.yaml


def _run_generate(args: argparse.Namespace) -> int:
    cfg = GenerateConfig(args.obstacles, args.bog, args.seed, args.size, args.cell, args.out)
    world, yaml_path = generate(cfg)
    info = world_info(world, yaml_path)
    if args.json:
        print(json.dumps(info, sort_keys=True))
    else:
        print(f"wrote {yaml_path} (+ .pgm, .bog.pgm, .png)")
    return 0


def load(path: Path, cell: float = 0.1) -> World:
    """Load a world for the CLI, translating file errors into :class:`CliError`."""
    p = path / "world.yaml" if path.is_dir() else path
    if not p.exists():
        raise CliError(f"no such world file: {p}")
    if p.suffix.lower() == ".mcap":
        from deploy.viz.record import RecordingError, recorded_world

        try:
            return recorded_world(p)
        except RecordingError as exc:
            raise CliError(str(exc)) from exc
    try:
        return load_world(p, cell_size=cell)
    except MapFormatError as exc:
        raise CliError(str(exc)) from exc
    except ValueError as exc:
        raise CliError(str(exc)) from exc


def map_info(path: Path) -> dict[str, Any] | None:
    """The shares (% of all cells) of a team's map: a recording's final map, or a map_server
    map with unknown cells; ``None`` for a ground-truth world (nothing unknown)."""
    suffix = path.suffix.lower()
    if suffix == ".mcap":
        from deploy.viz.record import final_map, read_summary

        m = final_map(path)
        summary = read_summary(path)
        states = m.states
        extra: dict[str, Any] = {
            "source": "recording", "sim_time_s": round(m.sim_time, 3),
            "recording_messages": summary.messages,
            "recording_s": round(summary.end_s - summary.start_s, 3),
        }  # fmt: skip
    elif suffix in (".yaml", ".yml"):
        from worldsim.files import load_team_map

        try:
            states, _ = load_team_map(path)
        except MapFormatError as exc:
            raise CliError(str(exc)) from exc
        if not (states == -1).any():
            return None
        extra = {"source": "map_server"}
    else:
        return None
    n = states.size
    return {
        **extra,
        "known_pct": round(100.0 * np.count_nonzero(states != -1) / n, 4),
        "free_pct": round(100.0 * np.count_nonzero(states == 0) / n, 4),
        "occupied_pct": round(100.0 * np.count_nonzero(states == 100) / n, 4),
        "unknown_pct": round(100.0 * np.count_nonzero(states == -1) / n, 4),
    }


def _run_info(args: argparse.Namespace) -> int:
    p = args.path / "world.yaml" if args.path.is_dir() else args.path
    info = world_info(load(args.path, args.cell), p)
    team_map = map_info(p)
    if team_map is not None:
        info["map"] = team_map
    _print_info(info, args.json)
    return 0


def _run_bench_kernels(args: argparse.Namespace) -> int:
    from deploy import kernel_bench

    here = Path(kernel_bench.__file__).resolve().parents[1]
    if args.before is None:
        print(json.dumps({"unit": "CPU ms per call, median", "after": kernel_bench.workloads()}))
        return 0
    if not (args.before / "agents" / "exploration" / "astar.py").is_file():
        raise CliError(f"--before {args.before}: not a checkout of this project")
    try:
        print(json.dumps(kernel_bench.compare(args.before.resolve(), here)))
    except RuntimeError as exc:
        raise CliError(str(exc)) from exc
    return 0


def _run_bench(args: argparse.Namespace) -> int:
    from deploy.machine import python_loop_s
    from worldsim.bench import run

    out = run(quick=args.quick, seed=args.seed)
    out["machine_python_loop_s"] = python_loop_s()  # to compare with other days' figures
    print(json.dumps(out, sort_keys=True))
    return 0
