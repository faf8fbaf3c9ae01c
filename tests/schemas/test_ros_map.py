"""ROS map_server codec: map_saver pixel values, row flip, and round trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from schemas import OccupancyGrid, Pose2D
from schemas.ros_map import (
    RosMapError,
    RosMapImageError,
    RosMapYamlError,
    generate_ros_map,
    parse_ros_map,
    parse_ros_map_meta,
    read_ros_map,
    write_ros_map,
)


def _trinary_grid() -> OccupancyGrid:
    rng = np.random.default_rng(3)
    cells = rng.choice(np.array([-1, 0, 100], dtype=np.int8), size=(6, 9))
    return OccupancyGrid.from_array(cells, 0.05, Pose2D(x=-2.0, y=1.5, theta=0.25))


def test_generate_writes_map_saver_pixels_with_rows_flipped() -> None:
    cells = np.array([[0, 100], [-1, 0]], dtype=np.int8)  # row 0 is the bottom
    files = generate_ros_map(OccupancyGrid.from_array(cells, 0.1))
    header, pixels = files.image.rsplit(b"\n", 1)[0], files.image[-4:]
    assert header.startswith(b"P5")
    # top image row = grid row 1 = [unknown, free]; bottom image row = grid row 0
    assert list(pixels) == [205, 254, 254, 0]
    meta = yaml.safe_load(files.yaml_text)
    assert meta["image"] == "map.pgm"
    assert meta["resolution"] == pytest.approx(0.1)


def test_trinary_grid_round_trips_through_ros_files() -> None:
    grid = _trinary_grid()
    files = generate_ros_map(grid)
    again = parse_ros_map(files.yaml_text, files.image)
    np.testing.assert_array_equal(again.to_array(), grid.to_array())
    assert again.origin.x == pytest.approx(-2.0)
    assert again.origin.theta == pytest.approx(0.25)
    assert again.resolution == pytest.approx(0.05)


def test_write_and_read_round_trip_on_disk(tmp_path: Path) -> None:
    grid = _trinary_grid()
    image = write_ros_map(grid, tmp_path / "office.yaml")
    assert image.name == "office.pgm"
    again = read_ros_map(tmp_path / "office.yaml")
    np.testing.assert_array_equal(again.to_array(), grid.to_array())


def test_intermediate_probabilities_are_thresholded_like_map_saver() -> None:
    cells = np.array([[10, 30, 70]], dtype=np.int8)
    files = generate_ros_map(OccupancyGrid.from_array(cells, 0.1))
    assert list(files.image[-3:]) == [254, 205, 0]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("resolution: 0.05\norigin: [0, 0]\n", "origin"),
        ("origin: [0, 0, 0]\n", "resolution"),
        ("resolution: -1\n", "> 0"),
        ("resolution: 0.1\nmode: fancy\n", "mode"),
        ("- just a list\n", "mapping"),
    ],
)
def test_bad_yaml_is_refused_with_a_message(text: str, message: str) -> None:
    files = generate_ros_map(_trinary_grid())
    with pytest.raises(RosMapError, match=message):
        parse_ros_map(text, files.image)


def test_undecodable_image_is_refused() -> None:
    with pytest.raises(RosMapImageError, match="cannot be decoded"):
        parse_ros_map("resolution: 0.1\n", b"not an image")


def test_colour_is_the_plain_mean_of_the_channels_and_trinary_averages_alpha_in() -> None:
    import io

    from PIL import Image

    # one pixel: pure red at full alpha; mean of RGB = 85 (occupied, p = 0.67),
    # mean of RGBA = (255 + 255) / 4 = 127.5 (p = 0.5: unknown)
    pixels = np.array([[[255, 0, 0, 255]]], dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(pixels, mode="RGBA").save(buffer, format="PNG")
    trinary = parse_ros_map("resolution: 0.1\n", buffer.getvalue())
    scale = parse_ros_map("resolution: 0.1\nmode: scale\n", buffer.getvalue())
    assert trinary.to_array().tolist() == [[-1]]
    assert scale.to_array().tolist() == [[100]]


def _png(pixels: np.ndarray, mode: str) -> bytes:
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(pixels.astype(np.uint8), mode=mode).save(buffer, format="PNG")
    return buffer.getvalue()


def _pgm(pixels: np.ndarray) -> bytes:
    rows, cols = pixels.shape
    return f"P5\n{cols} {rows}\n255\n".encode() + pixels.astype(np.uint8).tobytes()


# One image row, left to right: black, dark grey, mid grey, map_saver's unknown, white.
_ROW = np.array([[0, 60, 128, 205, 254]])


def test_trinary_yaml_written_by_hand_reads_as_map_server_does(tmp_path: Path) -> None:
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "floor.pgm").write_bytes(_pgm(np.vstack([_ROW, _ROW[:, ::-1]])))
    (tmp_path / "floor.yaml").write_text(
        "image: maps/floor.pgm\nresolution: 0.05\norigin: [-10.0, -5.0, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n"
    )
    grid = read_ros_map(tmp_path / "floor.yaml")
    # p = (255 - c) / 255: 1.0, 0.76, 0.50, 0.196 (not < 0.196), 0.004
    assert grid.to_array().tolist() == [  # row 0 is the image's bottom row
        [0, -1, -1, 100, 100],
        [100, 100, -1, -1, 0],
    ]
    assert (grid.origin.x, grid.origin.y, grid.resolution) == (-10.0, -5.0, 0.05)


def test_negate_turns_white_into_occupied() -> None:
    text = "image: m.pgm\nresolution: 0.1\nnegate: 1\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    grid = parse_ros_map(text, _pgm(_ROW))
    # p = c / 255 with negate: 0, 0.235, 0.50, 0.80, 0.996
    assert grid.to_array().tolist() == [[0, -1, -1, 100, 100]]


def test_scale_mode_spreads_the_band_between_the_thresholds_and_transparent_is_unknown() -> None:
    grey = np.array([[0, 60, 128, 180, 254, 128]])
    alpha = np.array([[255, 255, 255, 255, 255, 0]])
    text = "image: m.png\nresolution: 0.1\nmode: scale\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    grid = parse_ros_map(text, _png(np.stack([grey, alpha], axis=-1), "LA"))
    # mid grey: p = 127/255 = 0.498, 1 + 98 (0.498 - 0.196) / 0.454 = 66.2 -> 66;
    # grey 180: p = 0.294 -> 22.2 -> 22; the transparent mid grey stays unknown
    assert grid.to_array().tolist() == [[100, 100, 66, 22, 0, -1]]


def test_scale_files_from_the_writer_keep_free_occupied_and_unknown() -> None:
    cells = np.array([[-1, 0, 10, 40, 50, 90, 100]], dtype=np.int8)
    files = generate_ros_map(OccupancyGrid.from_array(cells, 0.1), mode="scale")
    assert files.image_name == "map.png"
    assert parse_ros_map_meta(files.yaml_text).mode == "scale"
    again = parse_ros_map(files.yaml_text, files.image).to_array()[0].tolist()
    assert again[:3] == [-1, 0, 0]  # 10 % is below free_thresh
    assert again[-2:] == [100, 100]
    assert 1 <= again[3] < again[4] <= 99  # inside the band, in order


def test_raw_mode_round_trips_every_cell_value(tmp_path: Path) -> None:
    cells = np.arange(-1, 101, dtype=np.int8).reshape(6, 17)
    grid = OccupancyGrid.from_array(cells, 0.2, Pose2D(x=1.0, y=2.0, theta=-0.5))
    image = write_ros_map(grid, tmp_path / "raw.yaml", mode="raw")
    assert image.name == "raw.pgm"
    again = read_ros_map(tmp_path / "raw.yaml")
    np.testing.assert_array_equal(again.to_array(), cells)
    assert again.origin.theta == pytest.approx(-0.5)


def test_raw_mode_reads_grey_levels_above_100_as_unknown() -> None:
    grid = parse_ros_map("resolution: 0.1\nmode: raw\n", _pgm(np.array([[0, 55, 100, 101, 255]])))
    assert grid.to_array().tolist() == [[0, 55, 100, -1, -1]]


def test_scale_files_round_trip_on_disk_as_png(tmp_path: Path) -> None:
    grid = _trinary_grid()
    image = write_ros_map(grid, tmp_path / "scaled.yaml", mode="scale")
    assert image.suffix == ".png"
    np.testing.assert_array_equal(
        read_ros_map(tmp_path / "scaled.yaml").to_array(), grid.to_array()
    )


def test_missing_image_and_bad_keys_raise_their_own_types(tmp_path: Path) -> None:
    (tmp_path / "map.yaml").write_text("image: gone.pgm\nresolution: 0.05\n")
    with pytest.raises(RosMapImageError, match=r"gone\.pgm"):
        read_ros_map(tmp_path / "map.yaml")
    (tmp_path / "noimage.yaml").write_text("resolution: 0.05\n")
    with pytest.raises(RosMapYamlError, match="image"):
        read_ros_map(tmp_path / "noimage.yaml")
    for text in ("resolution: 0.1\nnegate: maybe\n", "resolution: 0.1\nfree_thresh: 0.9\n"):
        with pytest.raises(RosMapYamlError):
            parse_ros_map_meta(text)
    assert issubclass(RosMapYamlError, RosMapError)
    assert issubclass(RosMapImageError, RosMapError)
