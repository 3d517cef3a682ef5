"""The one checker of a run's recorded history (STYLE habit 13, Jepsen).

Agents append what happened to ``RUN/history/<robot>.jsonl`` as it happens
(:mod:`protocol.runtime.history`): every patch a manager acknowledged to a worker, with its
cells; every (epoch, manager) a worker first accepted mail from; mails fenced for an old
epoch.  Afterwards this module decides, from those records and the final manager's map
(``RUN/global_map.npy``):

* ``acked_cells_lost`` — cells some manager acknowledged that the final global map does not
  hold (unknown there): must be 0, whatever manager died in between;
* ``split_brain`` — epochs in which workers accepted mail from more than one manager, plus
  acceptances of an epoch older than one the same worker had already accepted: must be 0.

The tests, ``fcoord bench failover`` and ``fcoord run`` all read it through
:func:`check_run`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from protocol.runtime.history import distinct_cells, unpack_cells

UNKNOWN = -1  # OccupancyGrid state of a cell nobody mapped


@dataclass(frozen=True, slots=True)
class Verdict:
    acked_cells: int
    acked_cells_lost: int
    split_brain: int
    fenced: int
    epochs: dict[int, list[str]] = field(default_factory=dict)  # epoch -> managers accepted
    lost_examples: tuple[int, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return {
            "acked_cells": self.acked_cells,
            "acked_cells_lost": self.acked_cells_lost,
            "split_brain": self.split_brain,
            "fenced_mails": self.fenced,
            "epochs": {str(k): v for k, v in sorted(self.epochs.items())},
        }


def read_records(history_dir: Path) -> dict[str, list[dict[str, Any]]]:
    """Each agent's records, in the order written (a torn last line is skipped)."""
    out: dict[str, list[dict[str, Any]]] = {}
    for path in sorted(history_dir.glob("*.jsonl")):
        rows: list[dict[str, Any]] = []
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                rows.append(json.loads(line))
            except ValueError:
                continue  # a SIGKILL while writing: that line never completed
        out[path.stem] = rows
    return out


def check(records: dict[str, list[dict[str, Any]]], final_map: np.ndarray | None) -> Verdict:
    chunks: list[np.ndarray] = []
    epochs: dict[int, set[str]] = {}
    stale = 0
    fenced = 0
    for rows in records.values():
        newest = 0
        for r in rows:
            if r.get("kind") == "ack":
                if "cells_dz" in r:
                    chunks.append(np.frombuffer(unpack_cells(r["cells_dz"]), dtype="<i4"))
                elif "cells_z" in r:  # histories written before the differences were packed
                    raw = unpack_cells(r["cells_z"], differences=False)
                    chunks.append(np.frombuffer(raw, dtype="<i4"))
                else:  # histories written before the cells were packed
                    chunks.append(np.asarray(r.get("cells", ()), dtype=np.int64))
            elif r.get("kind") == "accepted":
                term = int(r["term"])
                epochs.setdefault(term, set()).add(str(r["manager"]))
                if term < newest:
                    stale += 1
                newest = max(newest, term)
            elif r.get("kind") == "fenced":
                fenced += int(r.get("count", 0))
    size = 0 if final_map is None else int(final_map.size)
    acked = distinct_cells(np.concatenate(chunks), size) if chunks else np.zeros(0, np.int64)
    lost: list[int] = []
    if final_map is not None and acked.size:
        flat = final_map.reshape(-1)
        cells = acked[(acked >= 0) & (acked < flat.size)]
        lost = [int(c) for c in cells[flat[cells] == UNKNOWN]]
    elif acked.size:
        lost = acked.tolist()  # no final map at all: nothing acknowledged survived
    split = stale + sum(1 for managers in epochs.values() if len(managers) > 1)
    return Verdict(
        acked_cells=int(acked.size),
        acked_cells_lost=len(lost),
        split_brain=split,
        fenced=fenced,
        epochs={t: sorted(m) for t, m in epochs.items()},
        lost_examples=tuple(lost[:10]),
    )


def check_run(run_dir: Path) -> Verdict:
    """The verdict on a finished run directory."""
    path = run_dir / "global_map.npy"
    final_map = np.load(path) if path.is_file() else None
    return check(read_records(run_dir / "history"), final_map)
