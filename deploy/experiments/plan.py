"""The runs of an experiment: one per (configuration, obstacle density, seed).

A run is identified by a stable id (``c07-d05-s3``, ``frontier-nearest-pf-d10-s2``) that
names its directory ``OUT/runs/<id>``; its scenario is written there as ``input.toml``
(what ``fcoord run`` reads) so a run can be repeated by hand.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from deploy.experiments.configs import (
    DEFAULT_SETTINGS,
    RELATIVE_TS_ROWS,
    TABLE1,
    BaselineConfig,
    Table1Row,
    WorldSettings,
    baseline_scenario,
    density_code,
    table1_scenario,
)
from deploy.scenario import Scenario
from deploy.toml_out import to_toml

ExperimentKind = Literal["table1", "baselines", "sensitivity"]


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One run: which configuration, density and seed, and the scenario that realises it."""

    run_id: str
    config: str  # "1".."20" for Table 1, "policy/failure" for the baselines
    density: float
    seed: int
    scenario: Scenario


@dataclass(frozen=True, slots=True)
class ConfigInfo:
    """What the reports need to know about a configuration."""

    key: str
    label: str
    planners: int  # concurrent quantity (Table 1 column B)
    explorers: int  # concurrent quantity (Table 1 column C)
    timeout_s: float
    group: str  # for shading figures: "1E PP", "3E PF", "no failure", ...


@dataclass(frozen=True, slots=True)
class Plan:
    kind: ExperimentKind
    configs: tuple[ConfigInfo, ...]
    densities: tuple[float, ...]
    seeds: tuple[int, ...]
    runs: tuple[RunSpec, ...]
    settings: WorldSettings

    def config(self, key: str) -> ConfigInfo:
        for c in self.configs:
            if c.key == key:
                return c
        raise KeyError(key)


def _check(densities: Sequence[float], seeds: Sequence[int]) -> None:
    if not densities:
        raise ValueError("densities must not be empty")
    if not seeds:
        raise ValueError("seeds must not be empty")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct, got {list(seeds)}")
    for d in densities:
        if not 0 <= d <= 0.9:
            raise ValueError(f"density must be in [0, 0.9], got {d}")


def table1_plan(
    seeds: Sequence[int],
    rows: Sequence[int] | None = None,
    densities: Sequence[float] = (0.05, 0.10),
    settings: WorldSettings = DEFAULT_SETTINGS,
    relative_ts: bool = True,
) -> Plan:
    """Every (row, density, seed) of Table 1 (or of the ``rows`` subset); with
    ``relative_ts``, also each chosen row of :data:`RELATIVE_TS_ROWS` with task scores
    relative to the team mean (configuration ``"<row>r"``, run ids ``c03r-…``)."""
    _check(densities, seeds)
    chosen: list[Table1Row] = (
        list(TABLE1) if rows is None else [TABLE1[r - 1] for r in _valid_rows(rows)]
    )
    infos: list[ConfigInfo] = []
    runs: list[RunSpec] = []
    variants = [(row, False) for row in chosen]
    if relative_ts:
        variants += [(row, True) for row in chosen if row.row in RELATIVE_TS_ROWS]
    for row, rel in variants:
        tag = "r" if rel else ""
        sc0 = table1_scenario(row, densities[0], seeds[0], settings, relative_ts=rel)
        infos.append(
            ConfigInfo(
                key=f"{row.row}{tag}",
                label=f"{row.row}{tag}" + row.label[len(str(row.row)):],  # "3r: bog …"
                planners=row.planners,
                explorers=row.explorers,
                timeout_s=sc0.run.timeout_s,
                group=f"{row.explorers}E {row.test}",
            )
        )
        for d in densities:
            for s in seeds:
                runs.append(
                    RunSpec(
                        run_id=f"c{row.row:02d}{tag}-{density_code(d)}-s{s}",
                        config=f"{row.row}{tag}",
                        density=d,
                        seed=s,
                        scenario=table1_scenario(row, d, s, settings, relative_ts=rel),
                    )
                )
    return Plan("table1", tuple(infos), tuple(densities), tuple(seeds), tuple(runs), settings)


def _valid_rows(rows: Sequence[int]) -> list[int]:
    out: list[int] = []
    for r in rows:
        if not 1 <= r <= len(TABLE1):
            raise ValueError(f"Table 1 has configurations 1..{len(TABLE1)}, got {r}")
        if r not in out:
            out.append(r)
    return sorted(out)


def baselines_plan(
    configs: Sequence[BaselineConfig],
    seeds: Sequence[int],
    densities: Sequence[float] = (0.05, 0.10),
    settings: WorldSettings = DEFAULT_SETTINGS,
) -> Plan:
    _check(densities, seeds)
    if not configs:
        raise ValueError("configs must not be empty")
    infos: list[ConfigInfo] = []
    runs: list[RunSpec] = []
    for cfg in configs:
        sc0 = baseline_scenario(cfg, densities[0], seeds[0], settings)
        infos.append(
            ConfigInfo(
                key=cfg.key,
                label=cfg.label,
                planners=1,
                explorers=3,
                timeout_s=sc0.run.timeout_s,
                group="no failure" if cfg.failure == "none" else cfg.failure,
            )
        )
        for d in densities:
            for s in seeds:
                runs.append(
                    RunSpec(
                        run_id=f"{cfg.policy}-{cfg.failure.lower()}-{density_code(d)}-s{s}",
                        config=cfg.key,
                        density=d,
                        seed=s,
                        scenario=baseline_scenario(cfg, d, s, settings),
                    )
                )
    return Plan("baselines", tuple(infos), tuple(densities), tuple(seeds), tuple(runs), settings)


# --- scenario → TOML (what `fcoord run` reads) ------------------------------------------------
def scenario_to_toml(scenario: Scenario) -> str:
    """The scenario as a TOML file that :func:`deploy.scenario.parse_scenario` reads back
    to an equal ``Scenario`` (``None`` fields are left out: they are the defaults)."""
    doc = scenario.model_dump(mode="json", exclude_none=True)
    return to_toml(doc, header="written by fcoord experiment")
