"""Map snapshots on the wire: the grid and bog layer round-trip; bad ones are refused."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from protocol.codec import decode, encode
from protocol.mapgrid import decode_bog, decode_grid, encode_grid
from protocol.messages import MapSnapshot


def _snap(grid: np.ndarray, **kw: object) -> MapSnapshot:
    rows, cols = grid.shape
    fields: dict[str, object] = dict(sender="gm", sim_time=5.0, seq=1, rows=rows, cols=cols,
                                     resolution=0.1, cells=encode_grid(grid))
    fields.update(kw)
    return MapSnapshot.model_validate(fields)


def test_grid_and_bog_round_trip_through_the_codec() -> None:
    rng = np.random.default_rng(3)
    grid = rng.choice(np.array([-1, 0, 100], dtype=np.int8), size=(37, 53))
    bog = rng.random((37, 53)) < 0.2
    snap = _snap(grid, bog=np.packbits(bog.reshape(-1)).tobytes(), final=True)
    back = decode(encode(snap, "t"), team="t")
    assert isinstance(back, MapSnapshot) and back.final
    assert np.array_equal(decode_grid(back), grid)
    assert np.array_equal(decode_bog(back), bog)


def test_no_bog_layer_is_an_empty_mask() -> None:
    grid = np.full((4, 5), -1, dtype=np.int8)
    assert not decode_bog(_snap(grid)).any()


@pytest.mark.parametrize(
    ("cells", "match"),
    [
        (b"not zlib", "not zlib data"),
        (zlib.compress(np.zeros(19, np.int8).tobytes()), "19 cells, expected 4 × 5 = 20"),
        (zlib.compress(np.zeros(10_000, np.int8).tobytes()), "expected 4 × 5"),  # a bomb
        (zlib.compress(np.full(20, 7, np.int8).tobytes()), "values other than"),
    ],
)
def test_bad_cells_are_refused_with_the_reason(cells: bytes, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        decode_grid(_snap(np.zeros((4, 5), np.int8), cells=cells))


def test_a_bog_layer_of_the_wrong_size_is_refused() -> None:
    with pytest.raises(ValueError, match="bog layer of 1 bytes, expected 3"):
        decode_bog(_snap(np.zeros((4, 5), np.int8), bog=b"\x00"))
