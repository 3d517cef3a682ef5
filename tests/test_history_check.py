"""The run-history checker (deploy.history) on hand-made histories: packed and plain ack
cells, lost cells, split brain."""

from __future__ import annotations

import base64
import zlib
from pathlib import Path

import numpy as np

from deploy.history import check, read_records
from protocol.runtime.history import History, distinct_cells, pack_cells, unpack_cells


def _cells(*flat: int) -> bytes:
    return np.asarray(flat, dtype="<i4").tobytes()


def test_packed_cells_round_trip() -> None:
    raw = _cells(*range(0, 30_000, 3))
    assert unpack_cells(pack_cells(raw)) == raw
    assert len(pack_cells(raw)) < len(str(list(range(0, 30_000, 3)))) / 100
    # any int32 sequence: unsorted, repeated, negative, differences that overflow int32
    rng = np.random.default_rng(5)
    wild = rng.integers(-(2**31), 2**31, size=2_000, dtype=np.int64).astype("<i4")
    edge = np.asarray([2**31 - 1, -(2**31), 0, 0, -5, 2**31 - 1], dtype="<i4")
    for cells in (wild, edge, np.zeros(0, "<i4"), np.asarray([7], "<i4")):
        assert unpack_cells(pack_cells(cells.tobytes())) == cells.tobytes()


def test_distinct_cells_is_np_unique() -> None:
    rng = np.random.default_rng(3)
    cells = rng.integers(0, 500, size=5_000)
    assert np.array_equal(distinct_cells(cells, 500), np.unique(cells))
    odd = np.concatenate([cells, [-4, 900, 500, -4]])  # outside the grid: kept, in order
    assert np.array_equal(distinct_cells(odd, 500), np.unique(odd))
    assert distinct_cells(np.zeros(0, np.int32), 10).size == 0
    assert np.array_equal(distinct_cells(np.asarray([5, 2]), 0), [2, 5])


def test_acked_cells_missing_from_the_final_map_are_lost(tmp_path: Path) -> None:
    d = tmp_path / "history"
    h = History(d / "d1.jsonl")
    h.record("accepted", term=1, manager="gm")
    h.record("ack", seq=1, manager="gm", cells_dz=pack_cells(_cells(0, 1, 2)))
    h.record("ack", seq=2, manager="gm", cells_dz=pack_cells(_cells(2, 7)))
    h.close()
    old = History(d / "d2.jsonl")  # a history written before cells were packed
    old.record("ack", seq=1, manager="gm", cells=[3, 8])
    old.close()
    deflated = History(d / "d3.jsonl")  # … and one from before their differences were
    deflated.record("ack", seq=1, manager="gm", cells_z=base64.b64encode(
        zlib.compress(_cells(4, 8), 1)).decode("ascii"))  # fmt: skip
    deflated.close()
    final = np.zeros((3, 3), np.int8)
    final.reshape(-1)[[7, 8]] = -1  # unknown in the final map
    v = check(read_records(d), final)
    assert (v.acked_cells, v.acked_cells_lost, v.lost_examples) == (7, 2, (7, 8))
    assert v.split_brain == 0
    assert check(read_records(d), None).acked_cells_lost == 7  # no map: nothing survived


def test_two_managers_in_one_epoch_is_split_brain(tmp_path: Path) -> None:
    d = tmp_path / "history"
    for robot, manager in (("d1", "gm"), ("d2", "gm2")):
        h = History(d / f"{robot}.jsonl")
        h.record("accepted", term=2, manager=manager)
        h.close()
    assert check(read_records(d), np.zeros((2, 2), np.int8)).split_brain == 1


def test_a_run_into_a_reused_directory_starts_with_no_history(tmp_path: Path) -> None:
    """Robots append to their history files, so a deployment clears the previous run's
    history/, acked/, events.jsonl and final map first (a rerun into one --out was checked
    against both runs' acknowledgements: cells only the first run's map had counted as
    lost); what else is in the directory stays."""
    from deploy.launcher import fresh_run_dir

    out = tmp_path / "run"
    old = History(out / "history" / "d1.jsonl")
    old.record("acked", cells=[1, 2, 3])
    old.close()
    (out / "acked").mkdir()
    np.save(out / "acked" / "d9.npy", np.arange(3))
    (out / "input.toml").write_text("kept", encoding="utf-8")
    (out / "events.jsonl").write_text("{}\n", encoding="utf-8")
    # a failover run's final map, written in epoch 2: kept, it would keep this run's
    # epoch-1 manager from writing its own (Manager.write_final)
    (out / "final.json").write_text('{"manager": "gm2", "term": 2}\n', encoding="utf-8")
    np.save(out / "global_map.npy", np.zeros((2, 2), np.int8))
    fresh_run_dir(out)
    assert not any((out / n).exists() for n in ("history", "acked", "events.jsonl",
                                                  "final.json", "global_map.npy"))
    assert (out / "input.toml").read_text(encoding="utf-8") == "kept"
    new = History(out / "history" / "d1.jsonl")
    new.record("acked", cells=[7])
    new.close()
    assert [r.get("cells") for r in read_records(out / "history")["d1"]] == [[7]]
    fresh_run_dir(tmp_path / "not-there")  # nothing to remove: no error
