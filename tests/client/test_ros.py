"""occrisk.ros: map_server maps, OccupancyGrid and PoseWithCovariance without ROS.

The pixel rule is checked against hand-worked values and against a per-pixel
transliteration of map_server's loop (image_loader.cpp); quaternions against the
closed form of a rotation about z and against rotation matrices; the covariance
marginal against the selection A C A^T; the map conventions end to end through the
service (a robot standing on the one occupied cell).
"""

from __future__ import annotations

import array
import math
import runpy
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from occrisk import LocalRiskClient, ros, wire

from .conftest import ROOT

MAPS = ROOT / "examples" / "maps"
MAP_SAVER = {"occupied_thresh": 0.65, "free_thresh": 0.196}


# ------------------------------------------------------------------------------ helpers


def map_server_cell(pixel, *, mode, negate, occupied_thresh, free_thresh):
    """One pixel through map_server's loop, line by line (ROS 1 image_loader.cpp):
    grey + alpha loaded as RGBA; alpha averaged in only in trinary mode; in scale
    mode, as documented, any transparency is unknown; raw above 100 is unknown."""
    channels = list(pixel)
    if len(channels) == 2:
        channels = [channels[0]] * 3 + [channels[1]]
    n_channels = len(channels)
    has_alpha = n_channels == 4
    avg_channels = n_channels if mode == "trinary" or not has_alpha else n_channels - 1
    color_sum = 0
    for k in range(avg_channels):
        color_sum += channels[k]
    color_avg = color_sum / avg_channels
    alpha = channels[-1] if has_alpha else 255
    if negate:
        color_avg = 255 - color_avg
    if mode == "raw":
        value = int(color_avg)
        return value if value <= 100 else -1
    occ = (255 - color_avg) / 255.0
    if occ > occupied_thresh:
        return 100
    if occ < free_thresh:
        return 0
    if mode == "trinary" or alpha < 255:
        return -1
    ratio = (occ - free_thresh) / (occupied_thresh - free_thresh)
    return int(99 * ratio)


def write_pgm(path: Path, pixels, *, binary: bool = True, maxval: int = 255) -> Path:
    """A PGM (P5 or P2) of ``pixels`` (H, W), first row at the top; P2 with comments
    and ragged whitespace, as hand-written files have."""
    pixels = np.asarray(pixels)
    height, width = pixels.shape
    if binary:
        dtype = ">u2" if maxval > 255 else np.uint8
        body = pixels.astype(dtype).tobytes()
        path.write_bytes(f"P5\n# a comment\n{width} {height}\n{maxval}\n".encode() + body)
    else:
        rows = "\n".join("  ".join(str(v) for v in row) + " # row" for row in pixels)
        path.write_text(
            f"P2\n# made by a test\n{width}\t{height}\n# maxval next\n{maxval}\n{rows}\n"
        )
    return path


def write_map(directory: Path, image: str = "map.pgm", **overrides) -> Path:
    """A map_server YAML naming ``image``; ``overrides`` replace or add keys (None drops)."""
    keys = {
        "image": image,
        "resolution": "0.1",
        "origin": "[1.0, 2.0, 0.0]",
        "negate": "0",
        "occupied_thresh": "0.65",
        "free_thresh": "0.196",
        **overrides,
    }
    path = directory / "map.yaml"
    path.write_text("".join(f"{k}: {v}\n" for k, v in keys.items() if v is not None))
    return path


def cells(grid: wire.Grid) -> np.ndarray:
    assert grid.occupancy is not None
    return np.asarray(grid.occupancy).reshape(grid.height, grid.width)


def namespace(**fields) -> SimpleNamespace:
    return SimpleNamespace(**fields)


def quaternion(x=0.0, y=0.0, z=0.0, w=1.0) -> SimpleNamespace:
    return namespace(x=x, y=y, z=z, w=w)


def yaw_quaternion(yaw: float) -> SimpleNamespace:
    return quaternion(z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def occupancy_grid_msg(data, *, width=3, height=2, resolution=0.05, orientation=None, x=0, y=0):
    """A rospy-style nav_msgs/OccupancyGrid (plain attributes, data a tuple)."""
    origin = namespace(position=namespace(x=x, y=y, z=0.0), orientation=orientation or quaternion())
    info = namespace(resolution=resolution, width=width, height=height, origin=origin)
    return namespace(header=namespace(frame_id="map"), info=info, data=data)


def pose_msg(x, y, orientation, covariance) -> SimpleNamespace:
    """A geometry_msgs/PoseWithCovariance."""
    return namespace(
        pose=namespace(position=namespace(x=x, y=y, z=0.3), orientation=orientation),
        covariance=covariance,
    )


# -------------------------------------------------------------------------- pixel rule


def test_trinary_thresholds_by_hand_with_map_savers_values():
    # p = (255 - v) / 255: 0 -> 1; 89 -> 166/255 = 0.6510 > 0.65; 90 -> 0.6471;
    # 205 -> 50/255 = 0.19608 > 0.196 (map_saver's unknown grey stays unknown);
    # 206 -> 0.19216 < 0.196; 254 -> 0.0039.
    values = np.array([[0, 89, 90, 204, 205, 206, 254, 255]], dtype=np.uint8)
    out = ros.occupancy_from_image(values, **MAP_SAVER)
    assert out.dtype == np.int8
    assert out.tolist() == [[100, 100, -1, -1, -1, 0, 0, 0]]
    # negate: p = v / 255, so 49 -> 0.192 free, 50 -> 0.196078 unknown, 166 -> 0.651 occupied
    values = np.array([[0, 49, 50, 165, 166, 255]], dtype=np.uint8)
    out = ros.occupancy_from_image(values, negate=True, **MAP_SAVER)
    assert out.tolist() == [[0, 0, -1, -1, 100, 100]]


def test_thresholds_are_strict_inequalities():
    # 153/255 = 0.6 and 51/255 = 0.2 exactly: p equal to a threshold is neither side.
    values = np.array([[102, 204]], dtype=np.uint8)
    thresholds = {"occupied_thresh": 0.6, "free_thresh": 0.2}
    assert ros.occupancy_from_image(values, **thresholds).tolist() == [[-1, -1]]
    # scale: at occupied_thresh the ratio is 1 (99), at free_thresh 0
    assert ros.occupancy_from_image(values, mode="scale", **thresholds).tolist() == [[99, 0]]


def test_scale_maps_linearly_between_the_thresholds_and_truncates():
    # 153 -> p = 0.4, ratio (0.4 - 0.2) / 0.4 = 0.5, 99 * 0.5 = 49.5 -> 49;
    # 128 -> p = 0.49804, ratio 0.74510, 73.765 -> 73; 0 -> 100; 255 -> 0.
    values = np.array([[153, 128, 0, 255]], dtype=np.uint8)
    out = ros.occupancy_from_image(values, mode="scale", occupied_thresh=0.6, free_thresh=0.2)
    assert out.tolist() == [[49, 73, 100, 0]]


def test_raw_is_the_value_itself_and_above_100_is_unknown():
    values = np.array([[0, 50, 100, 101, 255]], dtype=np.uint8)
    assert ros.occupancy_from_image(values, mode="raw").tolist() == [[0, 50, 100, -1, -1]]
    negated = ros.occupancy_from_image(values, mode="raw", negate=True)
    assert negated.tolist() == [[-1, -1, -1, -1, 0]]  # 255 - v: 255, 205, 155, 154, 0
    # colour channels are averaged, then truncated: (10 + 20 + 31) / 3 = 20.33 -> 20
    rgb = np.array([[[10, 20, 31]]], dtype=np.uint8)
    assert ros.occupancy_from_image(rgb, mode="raw").tolist() == [[20]]


def test_alpha_is_averaged_in_trinary_mode_and_means_unknown_in_scale_mode():
    transparent_white = np.array([[[255, 255, 255, 0]]], dtype=np.uint8)
    # trinary: (255 * 3 + 0) / 4 = 191.25, p = 0.25: between the thresholds
    assert ros.occupancy_from_image(transparent_white, **MAP_SAVER).tolist() == [[-1]]
    # scale: colours only, p = 0: free; a grey between the thresholds, not opaque: unknown
    assert ros.occupancy_from_image(transparent_white, mode="scale", **MAP_SAVER).tolist() == [[0]]
    # opaque 128: p = 127/255 = 0.49804, 99 (0.49804 - 0.196) / 0.454 = 65.86 -> 65
    grey = np.array([[[128, 128, 128, 254], [128, 128, 128, 255]]], dtype=np.uint8)
    assert ros.occupancy_from_image(grey, mode="scale", **MAP_SAVER).tolist() == [[-1, 65]]
    # grey + alpha is RGBA with equal colours: (0 * 3 + 255) / 4 = 63.75, p = 0.75
    # (a plain two-channel mean, 127.5, would have said unknown)
    assert ros.occupancy_from_image(np.array([[[0, 255]]], np.uint8), **MAP_SAVER).tolist() == [
        [100]
    ]


@pytest.mark.parametrize("mode", ["trinary", "scale", "raw"])
@pytest.mark.parametrize("channels", [1, 2, 3, 4])
@pytest.mark.parametrize("negate", [False, True])
def test_every_pixel_follows_map_servers_loop(mode, channels, negate):
    rng = np.random.default_rng([channels, negate, len(mode)])
    image = rng.integers(0, 256, size=(7, 9, channels), dtype=np.uint8)
    image[0, :, -1] = 255  # some opaque pixels where there is alpha
    free, occupied = np.sort(rng.uniform(0, 1, 2))
    got = ros.occupancy_from_image(
        image, mode=mode, negate=negate, occupied_thresh=occupied, free_thresh=free
    )
    height, width = image.shape[:2]
    for row in range(height):
        for col in range(width):
            want = map_server_cell(
                tuple(int(v) for v in image[row, col]),
                mode=mode,
                negate=negate,
                occupied_thresh=occupied,
                free_thresh=free,
            )
            assert got[height - 1 - row, col] == want, (row, col, image[row, col])


def test_bad_images_and_thresholds_are_refused():
    pixels = np.zeros((2, 2), dtype=np.uint8)
    with pytest.raises(ValueError, match="uint8"):
        ros.occupancy_from_image(pixels.astype(np.uint16))
    with pytest.raises(ValueError, match="channels"):
        ros.occupancy_from_image(np.zeros((2, 2, 5), dtype=np.uint8))
    with pytest.raises(ValueError, match="mode"):
        ros.occupancy_from_image(pixels, mode="binary")
    with pytest.raises(ValueError, match="'occupied_thresh' must be in"):
        ros.occupancy_from_image(pixels, occupied_thresh=1.5)
    with pytest.raises(ValueError, match="'free_thresh' must be finite"):
        ros.occupancy_from_image(pixels, free_thresh=float("nan"))
    with pytest.raises(ValueError, match="'free_thresh' must be a number"):
        ros.occupancy_from_image(pixels, free_thresh="0.2")
    with pytest.raises(ValueError, match=r"'free_thresh' .* at most 'occupied_thresh'"):
        ros.occupancy_from_image(pixels, occupied_thresh=0.3, free_thresh=0.4)
    with pytest.raises(ValueError, match="below 'occupied_thresh'"):
        ros.occupancy_from_image(pixels, mode="scale", occupied_thresh=0.4, free_thresh=0.4)


# ---------------------------------------------------------------------------- load_map


@pytest.mark.parametrize("binary", [True, False], ids=["P5", "P2"])
def test_a_pixel_at_the_image_top_left_is_the_grids_top_left_cell(tmp_path, binary):
    image = np.full((3, 4), 254, dtype=np.uint8)
    image[0, 0] = 0
    write_pgm(tmp_path / "map.pgm", image, binary=binary)
    grid = ros.load_map(write_map(tmp_path), id="lab", unknown_probability=0.3)
    assert (grid.id, grid.width, grid.height) == ("lab", 4, 3)
    assert (grid.origin, grid.yaw, grid.resolution) == ([1.0, 2.0], 0.0, 0.1)
    assert grid.unknown_probability == 0.3 and grid.probabilities is None
    expected = [0] * 12
    expected[(3 - 1) * 4 + 0] = 100  # row height-1, column 0
    assert grid.occupancy == expected


def test_p2_p5_and_other_maxvals_give_the_same_grid(tmp_path):
    rng = np.random.default_rng(5)
    levels = rng.integers(0, 16, size=(6, 5))
    grids = []
    for name, pixels, binary, maxval in (
        ("p5.pgm", levels * 17, True, 255),
        ("p2.pgm", levels * 17, False, 255),
        ("p2_15.pgm", levels, False, 15),  # 4-bit: value / maxval is the intensity
        ("p5_16bit.pgm", levels * 17 * 257, True, 65535),
    ):
        write_pgm(tmp_path / name, pixels, binary=binary, maxval=maxval)
        grids.append(ros.load_map(write_map(tmp_path, image=name, mode="scale")))
    assert all(g == grids[0] for g in grids[1:])
    want = ros.occupancy_from_image((levels * 17).astype(np.uint8), mode="scale", **MAP_SAVER)
    assert grids[0].occupancy == want.ravel().tolist()


def test_a_ppm_colour_map_averages_its_channels(tmp_path):
    rgb = np.array([[[0, 0, 30], [250, 254, 255]]], dtype=np.uint8)  # dark blue, near white
    (tmp_path / "map.ppm").write_bytes(b"P6\n2 1\n255\n" + rgb.tobytes())
    assert ros.load_map(write_map(tmp_path, image="map.ppm")).occupancy == [100, 0]


def test_the_yaml_reader_takes_what_map_server_files_hold(tmp_path):
    directory = tmp_path / "maps"
    directory.mkdir()
    write_pgm(directory / "my map.pgm", [[0, 254]])
    path = directory / "map.yaml"
    path.write_text(
        "%YAML 1.2\n---\n# a map saved by hand\n"
        "image: 'my map.pgm'   # quoted: it has a space\n"
        "resolution: 5.0e-2\n"
        "origin:\n  - -10\n  - -10.5\n  - 0.25\n"
        "negate: false\nmode: trinary\noccupied_thresh: 0.65\nfree_thresh: .196\n"
        "name: ignored by map_server\n"
    )
    grid = ros.load_map(path)
    assert grid.origin == [-10.0, -10.5] and grid.yaw == 0.25 and grid.resolution == 0.05
    assert grid.occupancy == [100, 0]
    # an absolute image path; negate as 1
    write_map(tmp_path, image=str(directory / "my map.pgm"), negate="1")
    assert ros.load_map(tmp_path / "map.yaml").occupancy == [0, 100]


def test_the_origin_yaw_turns_the_grid_about_its_corner(tmp_path):
    # One occupied pixel at the image's top-right: grid cell (row 9, column 9), whose
    # centre is (0.95, 0.95) in the grid frame. Turned by 90 degrees about the origin
    # (1, 2), it is at (1 - 0.95, 2 + 0.95) in the world.
    image = np.full((10, 10), 254, dtype=np.uint8)
    image[0, 9] = 0
    write_pgm(tmp_path / "map.pgm", image)
    grid = ros.load_map(write_map(tmp_path, origin=f"[1.0, 2.0, {math.pi / 2!r}]"))
    assert grid.yaw == math.pi / 2 and cells(grid)[9, 9] == 100

    def p_at(x, y):
        body = {
            "robot": {
                "motion": {"model": "point", "dt": 0.1},
                "belief": {"mean": [x, y], "cov": [[0, 0], [0, 0]]},
                "shape": {"type": "circle", "radius": 0.01},
            },
            "controls": [[0.0, 0.0]],
            "grids": [grid.model_dump()],
        }
        with LocalRiskClient() as client:
            return client.risk(body).grid("map").p_collision.analytic[0]

    assert p_at(1 - 0.95, 2 + 0.95) == pytest.approx(1.0)
    assert p_at(1 + 0.95, 2 + 0.95) == pytest.approx(0.0)  # where it would be unturned


def test_png_maps_are_read_with_pillow(tmp_path):
    from PIL import Image  # the occrisk[ros] extra

    def load(image, name, **keys):
        image.save(tmp_path / name)
        return ros.load_map(write_map(tmp_path, image=name, **keys)).occupancy

    def rule(pixels, **keys):
        return ros.occupancy_from_image(pixels, **MAP_SAVER, **keys).ravel().tolist()

    rng = np.random.default_rng(11)
    rgba = rng.integers(0, 256, size=(5, 6, 4), dtype=np.uint8)
    rgba[..., 3] = np.where(rng.random((5, 6)) < 0.5, 255, rgba[..., 3])
    assert load(Image.fromarray(rgba, "RGBA"), "rgba.png", mode="scale") == rule(rgba, mode="scale")
    grey = rgba[..., 0]
    assert load(Image.fromarray(grey, "L"), "grey.png") == rule(grey)
    # 16-bit grey is cut to its high byte, as SDL_image reads it
    wide = grey.astype(np.uint16) * 256 + 255
    assert load(Image.fromarray(wide), "wide.png", mode="raw") == rule(grey, mode="raw")
    # a palette with a transparent entry: its colours and alpha
    index = np.array([[0, 1], [2, 1]], dtype=np.uint8)
    palette = Image.fromarray(index, "P")
    palette.putpalette([0, 0, 0, 255, 255, 255, 128, 128, 128])
    palette.info["transparency"] = 2
    shown = np.array([[[0, 0, 0, 255], [255] * 4], [[128, 128, 128, 0], [255] * 4]], np.uint8)
    assert (
        load(palette, "palette.png", mode="scale") == rule(shown, mode="scale") == [-1, 0, 100, 0]
    )
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    with pytest.raises(ValueError, match=r"cannot read the map image .*broken.png"):
        ros.load_map(write_map(tmp_path, image="broken.png"))


def test_the_pgm_reader_agrees_with_pillows(tmp_path):
    from PIL import Image

    rng = np.random.default_rng(8)
    pixels = rng.integers(0, 256, size=(9, 7), dtype=np.uint8)
    for name, binary in (("p5.pgm", True), ("p2.pgm", False)):
        write_pgm(tmp_path / name, pixels, binary=binary)
        with Image.open(tmp_path / name) as image:
            decoded = np.asarray(image)
        assert ros.load_map(write_map(tmp_path, image=name, mode="raw")).occupancy == (
            ros.occupancy_from_image(decoded, mode="raw").ravel().tolist()
        )
    with Image.open(MAPS / "room.pgm") as image:
        room = ros.occupancy_from_image(np.asarray(image), **MAP_SAVER)
    assert ros.load_map(MAPS / "room.yaml").occupancy == room.ravel().tolist()


def test_a_png_without_pillow_names_the_extra(tmp_path, monkeypatch):
    (tmp_path / "map.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    monkeypatch.setitem(sys.modules, "PIL", None)  # import PIL now fails
    with pytest.raises(ImportError, match=r"occrisk\[ros\]"):
        ros.load_map(write_map(tmp_path, image="map.png"))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"resolution": None, "origin": None}, "needs 'resolution', 'origin'"),
        ({"resolution": "-0.1"}, "'resolution' must be positive"),
        ({"resolution": "fine"}, "'resolution' must be a number"),
        ({"origin": "[1.0, 2.0]"}, r"'origin' must be \[x, y, yaw\]"),
        ({"origin": "[1.0, .nan, 0]"}, "'origin' must be a number"),
        ({"negate": "2"}, "'negate' must be 0 or 1"),
        ({"mode": "binary"}, "'mode' must be one of trinary, scale, raw"),
        ({"free_thresh": "0.9"}, "'free_thresh' .* at most 'occupied_thresh'"),
        ({"image": "missing.pgm"}, "cannot read the map image"),
        ({"origin": "[1, 2, 0"}, "unterminated list"),
        ({"origin": "{x: 1}"}, "unsupported YAML value"),
    ],
)
def test_bad_map_files_are_refused_naming_the_key(tmp_path, overrides, message):
    write_pgm(tmp_path / "map.pgm", [[0, 254]])
    with pytest.raises(ValueError, match=message):
        ros.load_map(write_map(tmp_path, **overrides))


def test_bad_yaml_lines_and_images_are_refused_with_where(tmp_path):
    write_pgm(tmp_path / "map.pgm", [[0, 254]])
    path = write_map(tmp_path)
    path.write_text(path.read_text() + "resolution: 0.2\n")
    with pytest.raises(ValueError, match=r"map.yaml:7: 'resolution' is given twice"):
        ros.load_map(path)
    path.write_text(path.read_text().replace("resolution: 0.2\n", "  nested\n"))
    with pytest.raises(ValueError, match=r"map.yaml:7: expected 'key: value'"):
        ros.load_map(path)
    for body, message in (
        (b"P5\n2 1\n255\n\x00", "truncated"),
        (b"P2\n2 1\n15\n3 16\n", "above its maxval 15"),
        (b"P2\n2 x 1\n", "malformed PNM header"),
        (b"P5\n0 1\n255\n", "width 0"),
    ):
        (tmp_path / "map.pgm").write_bytes(body)
        with pytest.raises(ValueError, match=message):
            ros.load_map(write_map(tmp_path))


# ----------------------------------------------------------------- OccupancyGrid messages


def test_a_rospy_occupancy_grid_becomes_a_grid():
    data = (0, 100, -1, 50, 0, 0)  # rospy: int8[] is a tuple of ints
    msg = occupancy_grid_msg(data, x=-3.5, y=2.0, orientation=yaw_quaternion(0.3))
    msg.info.resolution = float(np.float32(0.05))  # float32 on the wire: 0.0500000007
    grid = ros.from_occupancy_grid(msg, id="costmap", unknown_probability=0.9)
    assert (grid.id, grid.width, grid.height, grid.resolution) == ("costmap", 3, 2, 0.05)
    assert grid.origin == [-3.5, 2.0] and grid.yaw == pytest.approx(0.3, abs=1e-15)
    assert grid.occupancy == list(data) and grid.unknown_probability == 0.9


def test_an_rclpy_occupancy_grid_with_array_data_becomes_the_same_grid():
    data = array.array("b", [0, 100, -1, 50, 0, 0])  # rclpy: int8[] is array.array('b')
    rclpy = ros.from_occupancy_grid(occupancy_grid_msg(data))
    rospy = ros.from_occupancy_grid(occupancy_grid_msg(tuple(data)))
    as_numpy = ros.from_occupancy_grid(occupancy_grid_msg(np.array(data, dtype=np.int8)))
    as_bytes = ros.from_occupancy_grid(occupancy_grid_msg(bytes(np.array(data, np.int8))))
    as_uint8 = ros.from_occupancy_grid(occupancy_grid_msg(np.array(data, np.int8).view(np.uint8)))
    assert rclpy == rospy == as_numpy == as_bytes == as_uint8
    assert rclpy.occupancy == [0, 100, -1, 50, 0, 0]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda m: setattr(m, "data", (0, 0, 0)), r"has 3 values, but .* 3 x 2 = 6"),
        (lambda m: setattr(m, "data", (0, 0, 0, 0, 0, 101)), "1 values outside -1..100 .* index 5"),
        (lambda m: setattr(m, "data", np.zeros(6)), "must hold integers"),
        (lambda m: setattr(m, "data", np.zeros((2, 3), np.int8)), "must be flat"),
        (lambda m: setattr(m.info, "width", 0), "msg.info.width must be a positive whole"),
        (lambda m: setattr(m.info, "height", 2.0), "msg.info.height must be a positive whole"),
        (lambda m: setattr(m.info, "resolution", -1.0), "msg.info.resolution must be positive"),
        (lambda m: delattr(m, "info"), "msg has no 'info'"),
        (lambda m: delattr(m.info.origin.position, "y"), "msg.info.origin.position has no 'y'"),
        (
            lambda m: setattr(m.info.origin, "orientation", quaternion(w=0.0)),
            r"msg.info.origin.orientation must be a unit quaternion .*all zeros",
        ),
        (
            lambda m: setattr(m.info.origin, "orientation", quaternion(x=0.01, w=1.0)),
            "msg.info.origin.orientation is not a rotation about z: it tilts",
        ),
    ],
)
def test_bad_occupancy_grids_are_refused_naming_the_field(change, message):
    msg = occupancy_grid_msg((0,) * 6)
    change(msg)
    with pytest.raises(ValueError, match=message):
        ros.from_occupancy_grid(msg)


def test_a_tilt_within_the_tolerance_is_read_as_its_yaw():
    tilt = 0.5e-3  # rad about x, below MAX_TILT = 1e-3
    msg = occupancy_grid_msg(
        (0,) * 6, orientation=quaternion(x=math.sin(tilt / 2), w=math.cos(tilt / 2))
    )
    assert ros.from_occupancy_grid(msg).yaw == 0.0
    with pytest.raises(ValueError, match="tilts"):
        ros.from_occupancy_grid(msg, max_tilt=0.4e-3)


# ------------------------------------------------------------------------- quaternions


@pytest.mark.parametrize("yaw", np.linspace(-math.pi + 1e-9, math.pi, 13))
def test_yaw_of_a_rotation_about_z_is_its_angle(yaw):
    assert ros.quaternion_to_yaw(yaw_quaternion(yaw)) == pytest.approx(yaw, abs=1e-12)
    # -q is the same rotation; a sequence (x, y, z, w) works too
    q = yaw_quaternion(yaw)
    assert ros.quaternion_to_yaw([-q.x, -q.y, -q.z, -q.w]) == pytest.approx(yaw, abs=1e-12)


def test_yaw_of_a_tilted_rotation_is_the_heading_of_its_rotation_matrix():
    rng = np.random.default_rng(3)

    def axis_angle(axis, angle):  # quaternion (x, y, z, w) of a rotation about an axis
        return np.array([*(np.sin(angle / 2) * np.asarray(axis)), np.cos(angle / 2)])

    def product(a, b):  # Hamilton product of (x, y, z, w) quaternions
        (ax, ay, az, aw), (bx, by, bz, bw) = a, b
        return np.array(
            [
                aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw,
                aw * bw - ax * bx - ay * by - az * bz,
            ]
        )

    for _ in range(50):
        yaw, pitch, roll = (
            rng.uniform(-math.pi, math.pi),
            rng.uniform(-1.4, 1.4),
            rng.uniform(-3, 3),
        )
        q = product(
            axis_angle([0, 0, 1], yaw),
            product(axis_angle([0, 1, 0], pitch), axis_angle([1, 0, 0], roll)),
        )
        c, s = math.cos, math.sin
        rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
        ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
        rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
        matrix = rz @ ry @ rx
        heading = math.atan2(matrix[1, 0], matrix[0, 0])
        assert heading == pytest.approx(yaw, abs=1e-12)
        assert ros.quaternion_to_yaw(q) == pytest.approx(heading, abs=1e-9)
        tilt = math.acos(np.clip(matrix[2, 2], -1, 1))
        if tilt > 1e-2:
            with pytest.raises(ValueError, match="not a rotation about z"):
                ros.quaternion_to_yaw(q, max_tilt=1e-3)


def test_bad_quaternions_are_refused():
    with pytest.raises(ValueError, match="4 numbers"):
        ros.quaternion_to_yaw([0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match=r"unit quaternion .* norm 2"):
        ros.quaternion_to_yaw(quaternion(w=2.0))
    with pytest.raises(ValueError, match="orientation must be finite"):
        ros.quaternion_to_yaw(quaternion(w=float("nan")))
    with pytest.raises(ValueError, match="orientation must be a number"):
        ros.quaternion_to_yaw(quaternion(w="1"))


# ------------------------------------------------------------------ PoseWithCovariance


def random_covariance(seed: int) -> np.ndarray:
    factor = np.random.default_rng(seed).normal(size=(6, 6))
    return factor @ factor.T


def test_the_belief_is_the_x_y_yaw_marginal():
    cov = random_covariance(1)
    msg = pose_msg(1.5, -2.0, yaw_quaternion(2.5), tuple(cov.ravel()))  # rospy: a tuple
    belief = ros.belief_from_pose_with_covariance(msg)
    select = np.zeros((3, 6))
    select[[0, 1, 2], [0, 1, 5]] = 1.0  # (x, y, yaw) = A (x, y, z, roll, pitch, yaw)
    assert belief.mean == pytest.approx([1.5, -2.0, 2.5], abs=1e-12)
    np.testing.assert_allclose(belief.cov, select @ cov @ select.T, rtol=1e-12)
    assert isinstance(belief, wire.GaussianBelief)


def test_stamped_odometry_and_rclpy_poses_are_accepted():
    cov = random_covariance(2)
    inner = pose_msg(0.5, 0.25, yaw_quaternion(-1.0), cov.ravel())  # rclpy: a numpy array
    want = ros.belief_from_pose_with_covariance(inner)
    stamped = namespace(header=namespace(frame_id="map"), pose=inner)
    odometry = namespace(header=None, child_frame_id="base_link", pose=inner, twist=None)
    assert ros.belief_from_pose_with_covariance(stamped) == want
    assert ros.belief_from_pose_with_covariance(odometry) == want
    zero = pose_msg(0.0, 0.0, quaternion(), [0.0] * 36)  # a singular (exact) pose is fine
    assert ros.belief_from_pose_with_covariance(zero).cov == [[0.0] * 3] * 3


@pytest.mark.parametrize(
    ("covariance", "message"),
    [
        ([0.0] * 35, "msg.covariance must be 36 finite numbers"),
        ([float("nan")] + [0.0] * 35, "msg.covariance must be 36 finite numbers"),
        (["a"] * 36, "msg.covariance must be 36 numbers"),
        (np.diag([1.0, 1, 1, 1, 1, -0.5]).ravel(), "not positive semi-definite"),
        (np.eye(6).ravel() + np.eye(36)[1] * 0.3, "not symmetric"),  # cov[0, 1] only
    ],
)
def test_bad_covariances_are_refused(covariance, message):
    with pytest.raises(ValueError, match=message):
        ros.belief_from_pose_with_covariance(pose_msg(0, 0, quaternion(), covariance))


def test_a_stamped_pose_names_its_fields_in_errors():
    stamped = namespace(pose=pose_msg(0, 0, quaternion(w=0.5), [0.0] * 36))
    with pytest.raises(ValueError, match=r"msg.pose.pose.orientation must be a unit quaternion"):
        ros.belief_from_pose_with_covariance(stamped)
    with pytest.raises(ValueError, match="msg has no 'pose'"):
        ros.belief_from_pose_with_covariance(namespace(covariance=[0.0] * 36))


# --------------------------------------------------------------------------- examples


def test_the_example_map_is_what_make_map_writes(tmp_path):
    make_map = runpy.run_path(str(MAPS / "make_map.py"), run_name="make_map")
    for written in make_map["write"](tmp_path):
        assert written.read_bytes() == (MAPS / written.name).read_bytes(), written.name


def test_the_example_map_has_its_room_where_the_yaml_puts_it():
    grid = ros.load_map(MAPS / "room.yaml")
    assert (grid.width, grid.height, grid.resolution, grid.origin, grid.yaw) == (
        120,
        80,
        0.05,
        [-1.0, -0.5],
        0.0,
    )
    occupancy = cells(grid)

    def at(x, y):  # the cell under a world point
        i = math.floor((x - grid.origin[0]) / grid.resolution)
        j = math.floor((y - grid.origin[1]) / grid.resolution)
        return occupancy[j, i]

    # map frame + origin (-1, -0.5): pillar (1.8..2.2, 1.2..1.6) -> world (0.8..1.2, 0.7..1.1)
    assert at(1.0, 0.9) == 100
    assert at(3.05, 1.5) == 0 and at(3.05, 0.5) == 100  # the doorway in the inner wall
    assert at(4.5, 3.0) == -1  # the unexplored corner
    assert at(-0.97, 1.0) == 100 and at(0.0, 1.5) == 0  # the outer wall; the start
    assert set(np.unique(occupancy)) == {-1, 0, 100}


def test_the_ros_example_runs(tmp_path):
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "ros_map.py"), "--samples", "500"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    assert "map room.yaml: 120 x 80 cells of 0.05 m" in out.stdout
    example = runpy.run_path(str(ROOT / "examples" / "ros_map.py"), run_name="ros_map")
    body = example["request"](500)
    assert body["grids"][0] == ros.load_map(MAPS / "room.yaml", id="room").model_dump()
    assert body["robot"]["belief"]["mean"] == [0.0, 1.5, 0.0]
    with LocalRiskClient() as client:
        result = client.risk(body)
    printed = out.stdout.split("P(collision on the way) = ")[1].split()[0]
    assert float(printed) == pytest.approx(result.trajectory.p_collision.monte_carlo, abs=5e-5)
