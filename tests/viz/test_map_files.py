"""A team's map as a ROS map_server pair: the -1/0/100 pixels, the YAML, and back as a world."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from worldsim.files import load_team_map, load_world, save_team_map
from worldsim.formats import MapFormatError, read_pgm, read_ros_yaml, write_occupancy_map


def _states() -> np.ndarray:
    rng = np.random.default_rng(5)
    states = rng.choice(np.array([-1, 0, 100], dtype=np.int8), size=(30, 40), p=[0.3, 0.6, 0.1])
    states[10:20, 10:20] = 0  # a free block around the start
    return states


def test_pixels_and_yaml_follow_map_saver_trinary(tmp_path: Path) -> None:
    states = np.array([[-1, 0, 100]], dtype=np.int8)
    saved = save_team_map(states, tmp_path, 0.1)
    assert saved.yaml == tmp_path / "global_map.yaml" and saved.bog_pgm is None
    img, maxval = read_pgm(saved.pgm)
    assert maxval == 255 and img.tolist() == [[205, 254, 0]]
    meta = read_ros_yaml(saved.yaml)
    assert (meta.mode, meta.negate, meta.origin) == ("trinary", 0, (0.0, 0.0, 0.0))
    assert (meta.occupied_thresh, meta.free_thresh, meta.resolution) == (0.65, 0.196, 0.1)


def test_round_trip_values_bog_and_start(tmp_path: Path) -> None:
    states = _states()
    bog = np.zeros(states.shape, dtype=np.bool_)
    bog[12:14, 12:18] = True
    bog[0, :] = True  # on unknown/occupied cells: dropped (bog is known ground only)
    saved = save_team_map(states, tmp_path / "m.yaml", 0.2, bog=bog, start=(3.0, 3.0))
    back, meta = load_team_map(saved.yaml)
    assert back.dtype == np.int8 and np.array_equal(back, states)
    assert meta.resolution == 0.2
    world = load_world(saved.yaml)
    assert np.array_equal(world.occupied, states != 0)  # unknown is blocked as a world
    assert np.array_equal(world.bog, bog & (states == 0))
    assert world.start == (3.0, 3.0) and world.cell_size == 0.2
    assert world.explorable[15, 15]


@pytest.mark.parametrize(
    ("mode", "pixels", "values"),
    [
        ("raw", [0, 100, 255, 37], [0, 100, -1, 37]),
        ("scale", [254, 0, 150, 200], [0, 100, 48, 4]),
    ],
)
def test_other_modes_read_as_map_server_does(
    tmp_path: Path, mode: str, pixels: list[int], values: list[int]
) -> None:
    (tmp_path / "m.pgm").write_bytes(b"P5 4 1 255\n" + bytes(pixels))
    (tmp_path / "m.yaml").write_text(f"image: m.pgm\nresolution: 0.1\nmode: {mode}\n")
    states, _ = load_team_map(tmp_path / "m.yaml")
    assert states.tolist() == [values]


def test_bad_inputs_name_what_is_wrong(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="only -1"):
        write_occupancy_map(tmp_path / "m.yaml", np.array([[3]], dtype=np.int8), 0.1)
    with pytest.raises(ValueError, match="resolution"):
        write_occupancy_map(tmp_path / "m.yaml", np.zeros((2, 2), dtype=np.int8), 0.0)
    (tmp_path / "x.yaml").write_text("image: nope.pgm\nresolution: 0.1\n")
    with pytest.raises(MapFormatError, match=r"nope\.pgm"):
        load_team_map(tmp_path / "x.yaml")
