"""World files: MovingAI maps, ROS map_server PGM + YAML, PNG, save/load round trip, errors."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from tests.worldsim.helpers import ARENA_MAP, grid_world, needs_arena
from worldsim.files import COLOUR_BOG, COLOUR_FREE, COLOUR_OBSTACLE, load_world, save_world
from worldsim.formats import MapFormatError, read_pgm, read_png_size, write_pgm
from worldsim.generate import generate_world


def decode_png(path: Path) -> np.ndarray:
    """Minimal decoder for our own PNGs (8-bit RGB, filter 0)."""
    data = path.read_bytes()
    pos, idat, w, h = 8, b"", 0, 0
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + n]
        if kind == b"IHDR":
            w, h = struct.unpack(">II", body[:8])
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(h, w * 3 + 1)
    assert (raw[:, 0] == 0).all()
    return raw[:, 1:].reshape(h, w, 3)


@needs_arena
def test_movingai_arena_loads() -> None:
    w = load_world(ARENA_MAP)
    assert (w.rows, w.cols) == (49, 49)
    assert w.cell_size == 0.1
    assert w.occupied[0].all()  # the arena is walled
    assert w.explorable.any() and not (w.explorable & w.occupied).any()
    assert w.is_free(*w.start)


def test_movingai_swamp_is_bog(tmp_path: Path) -> None:
    p = tmp_path / "m.map"
    p.write_text("type octile\nheight 2\nwidth 3\nmap\n.S@\nGTW\n", encoding="ascii")
    w = load_world(p, cell_size=0.5)
    assert w.occupied.tolist() == [[False, False, True], [False, True, True]]
    assert w.bog.tolist() == [[False, True, False], [False, False, False]]
    assert w.cell_size == 0.5


def test_movingai_error_names_file_and_line(tmp_path: Path) -> None:
    p = tmp_path / "bad.map"
    p.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n.x.\n", encoding="ascii")
    with pytest.raises(MapFormatError) as err:
        load_world(p)
    assert err.value.line == 6 and str(p) in str(err.value)


def _ros(tmp_path: Path, yaml: str, pgm: bytes, name: str = "m") -> Path:
    (tmp_path / f"{name}.pgm").write_bytes(pgm)
    y = tmp_path / f"{name}.yaml"
    y.write_text(yaml, encoding="utf-8")
    return y


def test_ros_map_thresholds_negate_and_unknown(tmp_path: Path) -> None:
    # values: 254 free, 0 occupied, 205 unknown (p = 0.196..0.65) -> blocked
    pgm = b"P2\n# comment\n3 2\n255\n254 0 205\n254 254 0\n"
    y = _ros(
        tmp_path,
        "image: m.pgm\nresolution: 0.05\norigin: [-1.0, 2.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n",
        pgm,
    )
    w = load_world(y)
    assert w.cell_size == 0.05
    assert w.occupied.tolist() == [[False, True, True], [False, False, True]]
    # negate 1: black is free
    y2 = _ros(tmp_path, "image: n.pgm\nresolution: 0.05\nnegate: 1\n", pgm, name="n")
    w2 = load_world(y2)
    assert w2.occupied.tolist() == [[True, False, True], [True, True, False]]


def test_ros_binary_pgm(tmp_path: Path) -> None:
    img = np.array([[254, 254, 0, 254]] * 3, dtype=np.uint8)
    write_pgm(tmp_path / "b.pgm", img)
    back, maxval = read_pgm(tmp_path / "b.pgm")
    assert maxval == 255 and np.array_equal(back, img)
    (tmp_path / "b.yaml").write_text("image: b.pgm\nresolution: 0.1\n", encoding="utf-8")
    w = load_world(tmp_path / "b.yaml")
    assert w.occupied[:, 2].all() and w.occupied.sum() == 3


@pytest.mark.parametrize(
    ("yaml", "line", "words"),
    [
        ("image: m.pgm\nresolution: fast\n", 2, "resolution"),
        ("image: m.pgm\nresolution: 0.1\nnegate: 2\n", 3, "negate"),
        ("image: m.pgm\nresolution: 0.1\norigin: [1, 2]\n", 3, "origin"),
        ("image: m.pgm\n  nested: 1\n", 2, "nested"),
        ("image: m.pgm\nresolution 0.1\n", 2, "key: value"),
        ("image: m.pgm\n", 1, "resolution"),
        ("resolution: 0.1\norigin: [0, 0, 0\n", 2, "unterminated"),
        ("image: m.pgm\nresolution: 0.1\nfree_thresh: 0.9\n", 3, "free_thresh"),
    ],
)
def test_ros_yaml_errors_name_file_and_line(
    tmp_path: Path, yaml: str, line: int, words: str
) -> None:
    y = _ros(tmp_path, yaml, b"P2\n1 1\n255\n254\n")
    with pytest.raises(MapFormatError) as err:
        load_world(y)
    assert err.value.line == line, str(err.value)
    assert str(y) in str(err.value) and words in str(err.value)


@pytest.mark.parametrize(
    ("pgm", "words"),
    [
        (b"P6\n1 1\n255\n\x00\x00\x00", "magic"),
        (b"P5\n4 4\n255\n\x00\x00", "bytes"),
        (b"P5\n4 x\n255\n", "header"),
        (b"P5\n4", "truncated"),
    ],
)
def test_bad_pgm_errors_name_file(tmp_path: Path, pgm: bytes, words: str) -> None:
    y = _ros(tmp_path, "image: m.pgm\nresolution: 0.1\n", pgm)
    with pytest.raises(MapFormatError) as err:
        load_world(y)
    assert "m.pgm" in str(err.value) and words in str(err.value)
    assert err.value.line >= 1


def test_missing_image_and_unknown_suffix(tmp_path: Path) -> None:
    y = tmp_path / "x.yaml"
    y.write_text("image: nope.pgm\nresolution: 0.1\n", encoding="utf-8")
    with pytest.raises(MapFormatError, match=r"nope\.pgm"):
        load_world(y)
    with pytest.raises(ValueError, match="unknown world file type"):
        load_world(tmp_path / "x.txt")


def test_save_load_round_trip(tmp_path: Path) -> None:
    w = generate_world(size_m=9.6, obstacle_density=0.1, bog_fraction=0.05, seed=4)
    saved = save_world(w, tmp_path)
    assert saved.yaml == tmp_path / "world.yaml"
    for p in (saved.yaml, saved.pgm, saved.bog_pgm, saved.png):
        assert p is not None and p.exists()
    back = load_world(saved.yaml)
    assert np.array_equal(back.occupied, w.occupied)
    assert np.array_equal(back.bog, w.bog)
    assert np.array_equal(back.explorable, w.explorable)
    assert back.cell_size == w.cell_size
    assert back.start == w.start and back.start_radius_m == w.start_radius_m
    # a stem works as well as a directory
    saved2 = save_world(w, tmp_path / "sub" / "mine")
    assert saved2.yaml.name == "mine.yaml" and saved2.pgm.name == "mine.pgm"
    # without the picture (runs with --no-map): the same world, no PNG
    bare = save_world(w, tmp_path / "bare" / "world", png=False)
    assert bare.png is None and not list((tmp_path / "bare").glob("*.png"))
    assert np.array_equal(load_world(bare.yaml).occupied, w.occupied)


def test_png_colours(tmp_path: Path) -> None:
    w = grid_world(["....", ".#~.", "...."], start=(0.05, 0.05))
    saved = save_world(w, tmp_path / "w", png_scale=3)
    assert saved.png is not None
    assert read_png_size(saved.png) == (12, 9)
    img = decode_png(saved.png)
    assert tuple(img[4, 4]) == COLOUR_OBSTACLE  # cell (1, 1)
    assert tuple(img[4, 7]) == COLOUR_BOG  # cell (1, 2)
    assert tuple(img[7, 10]) == COLOUR_FREE  # cell (2, 3)
