"""ROS maps and messages without ROS: map_server maps, ``nav_msgs/OccupancyGrid`` and
``geometry_msgs/PoseWithCovariance`` to occrisk's wire models.

>>> from occrisk import ros
>>> grid = ros.load_map("maps/room.yaml")                     # doctest: +SKIP
>>> grid = ros.from_occupancy_grid(msg)                       # doctest: +SKIP
>>> belief = ros.belief_from_pose_with_covariance(amcl_pose)  # doctest: +SKIP

Messages are duck-typed: anything with the attributes of the ROS message (a rospy or
rclpy message, a ``types.SimpleNamespace``) is accepted, so no ROS installation is
needed. map_server's PGM images (P2/P5, and PPM P3/P6) are read here; PNG and other
image formats need Pillow (``pip install "occrisk[ros]"``).

Conventions, as ROS's: an image's row 0 is the top of the map, an OccupancyGrid's
row 0 the bottom (the side of the origin); the map origin ``[x, y, yaw]`` is the pose
of the corner of cell (0, 0), in metres and radians (counter-clockwise).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from . import wire

__all__ = [
    "MAX_TILT",
    "belief_from_pose_with_covariance",
    "from_occupancy_grid",
    "load_map",
    "occupancy_from_image",
    "quaternion_to_yaw",
]

MapMode = Literal["trinary", "scale", "raw"]
MAP_MODES: tuple[str, ...] = ("trinary", "scale", "raw")
#: How far (rad) a grid's origin orientation may tilt out of the plane and still be
#: read as a rotation about z alone: 1 mrad, about 0.06 degrees.
MAX_TILT = 1e-3
#: How far a quaternion's norm may be from 1 (messages carry rounded values).
UNIT_TOLERANCE = 1e-3
#: The installation hint for image formats other than PGM/PPM.
EXTRA = 'pip install "occrisk[ros]"'
#: Occupancy of a known-free and a known-occupied cell, and of an unknown one.
FREE, OCCUPIED, UNKNOWN = 0, 100, -1
#: map_server's YAML keys that must be present (``mode`` is optional: trinary).
REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")


# ----------------------------------------------------------------------- map_server maps


def load_map(
    path: str | Path,
    *,
    id: str = "map",
    unknown_probability: float = 0.5,
) -> wire.Grid:
    """Read a map_server map (its YAML file and the image it names) as a grid.

    Parameters
    ----------
    path : str or Path
        The map's YAML file: ``image`` (absolute, or relative to the YAML file),
        ``resolution`` (m per pixel), ``origin`` ``[x, y, yaw]`` (m, m, rad: the pose
        of the image's lower-left corner), ``negate`` (0/1), ``occupied_thresh``,
        ``free_thresh`` and optionally ``mode`` (``trinary``, the default, ``scale``
        or ``raw``). Flat ``key: value`` lines, as map_saver writes them.
    id : str
        The grid's name in requests and responses.
    unknown_probability : float
        Occupancy probability given to unknown (-1) cells, in [0, 1].

    Returns
    -------
    wire.Grid
        ``width`` x ``height`` = the image's size in pixels, ``occupancy`` row-major
        with row 0 at the bottom of the image (as nav_msgs/OccupancyGrid), ``origin``
        and ``yaw`` from the YAML's origin.

    Raises
    ------
    ValueError
        A missing or malformed key (named), an unreadable image.
    ImportError
        The image is not PGM/PPM and Pillow (the ``occrisk[ros]`` extra) is missing.

    See Also
    --------
    occupancy_from_image : map_server's rule from pixels to occupancy.
    """
    path = Path(path)
    meta = _read_map_yaml(path)
    missing = [key for key in REQUIRED_KEYS if key not in meta]
    if missing:
        raise ValueError(f"{path}: map_server's YAML needs {', '.join(map(repr, missing))}")
    image = meta["image"]
    if not isinstance(image, str) or not image:
        raise ValueError(f"{path}: 'image' must be a file name, got {image!r}")
    resolution = _number(meta["resolution"], f"{path}: 'resolution'")
    if resolution <= 0:
        raise ValueError(f"{path}: 'resolution' must be positive (m per pixel), got {resolution}")
    origin = meta["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise ValueError(f"{path}: 'origin' must be [x, y, yaw] (m, m, rad), got {origin!r}")
    x, y, yaw = (_number(v, f"{path}: 'origin'") for v in origin)
    negate = meta["negate"]
    if negate not in (0, 1):  # True and False compare equal to 1 and 0
        raise ValueError(f"{path}: 'negate' must be 0 or 1 (or true/false), got {negate!r}")
    mode = meta.get("mode", "trinary")
    if mode not in MAP_MODES:
        raise ValueError(f"{path}: 'mode' must be one of {', '.join(MAP_MODES)}, got {mode!r}")
    image_path = Path(image).expanduser()
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    occupied_thresh = _number(meta["occupied_thresh"], f"{path}: 'occupied_thresh'")
    free_thresh = _number(meta["free_thresh"], f"{path}: 'free_thresh'")
    try:
        occupancy = occupancy_from_image(
            _read_image(image_path),
            mode=mode,
            negate=bool(negate),
            occupied_thresh=occupied_thresh,
            free_thresh=free_thresh,
        )
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    return _grid(
        id=id,
        origin=(x, y),
        yaw=yaw,
        resolution=resolution,
        occupancy=occupancy,
        unknown_probability=unknown_probability,
    )


def occupancy_from_image(
    image: npt.ArrayLike,
    *,
    mode: MapMode = "trinary",
    negate: bool = False,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
) -> npt.NDArray[np.int8]:
    """map_server's rule from image pixels to ROS occupancy (0..100, -1 unknown).

    Per pixel, ``v`` is the mean of its channels (in trinary mode the alpha channel
    is averaged in, as map_server does; in scale and raw modes it is not), with
    ``v = 255 - v`` when ``negate``. Then ``p = (255 - v) / 255`` and

    - trinary: ``p > occupied_thresh`` -> 100, ``p < free_thresh`` -> 0, else -1;
    - scale: the same, except that between the thresholds an opaque pixel gets
      ``int(99 (p - free_thresh) / (occupied_thresh - free_thresh))`` (0..99) and
      any transparency (alpha below 255) -1;
    - raw: ``int(v)`` itself; values above 100 are not occupancies and become -1
      (map_server writes them through as bytes, where 255 reads as -1).

    Parameters
    ----------
    image : array_like of uint8, shape (H, W) or (H, W, C)
        Rows from the top of the map down, as stored in an image file. C is 1 (grey),
        2 (grey, alpha), 3 (RGB) or 4 (RGBA); grey with alpha counts as RGBA with
        equal colours, as SDL_image (map_server's image reader) expands it.
    mode : {'trinary', 'scale', 'raw'}
    negate : bool
        Whiter pixels are occupied instead of free (thresholds are not negated).
    occupied_thresh, free_thresh : float
        Thresholds on p in [0, 1], ``free_thresh <= occupied_thresh`` (strictly less
        in scale mode); the defaults are map_saver's.

    Returns
    -------
    ndarray of int8, shape (H, W)
        Row 0 is the bottom of the map (the image's last row), as in
        nav_msgs/OccupancyGrid: ``.ravel()`` is the message's ``data``.

    Raises
    ------
    ValueError
        An image that is not 8-bit with 1 to 4 channels, an unknown mode, thresholds
        outside [0, 1] or in the wrong order.
    """
    pixels = np.asarray(image)
    if pixels.dtype != np.uint8:
        raise ValueError(f"image must be 8-bit (uint8), got {pixels.dtype}")
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    if pixels.ndim != 3 or not 1 <= pixels.shape[2] <= 4 or pixels.shape[0] * pixels.shape[1] == 0:
        raise ValueError(f"image must be (H, W) or (H, W, 1..4 channels), got {pixels.shape}")
    if mode not in MAP_MODES:
        raise ValueError(f"mode must be one of {', '.join(MAP_MODES)}, got {mode!r}")
    for name, value in (("occupied_thresh", occupied_thresh), ("free_thresh", free_thresh)):
        if not 0.0 <= _number(value, f"'{name}'") <= 1.0:
            raise ValueError(f"'{name}' must be in [0, 1], got {value}")
    if free_thresh > occupied_thresh or (mode == "scale" and free_thresh == occupied_thresh):
        order = "below" if mode == "scale" else "at most"
        raise ValueError(
            f"'free_thresh' ({free_thresh}) must be {order} 'occupied_thresh' ({occupied_thresh})"
        )
    if pixels.shape[2] == 2:  # grey + alpha -> RGBA, as SDL_image loads it
        pixels = pixels[:, :, [0, 0, 0, 1]]
    has_alpha = pixels.shape[2] == 4
    colours = pixels if mode == "trinary" or not has_alpha else pixels[:, :, :-1]
    value = colours.sum(axis=2, dtype=np.int64) / colours.shape[2]
    if negate:
        value = 255.0 - value
    if mode == "raw":
        raw = value.astype(np.int64)  # truncation, as map_server's unsigned char
        out = np.where(raw <= OCCUPIED, raw, UNKNOWN)
    else:
        p = (255.0 - value) / 255.0
        out = np.full(p.shape, UNKNOWN, dtype=np.int64)
        if mode == "scale":
            between = (p >= free_thresh) & (p <= occupied_thresh)
            if has_alpha:
                between &= pixels[:, :, -1] == 255
            ratio = (p[between] - free_thresh) / (occupied_thresh - free_thresh)
            out[between] = (99.0 * ratio).astype(np.int64)
        out[p > occupied_thresh] = OCCUPIED
        out[p < free_thresh] = FREE
    return np.ascontiguousarray(out[::-1].astype(np.int8))  # row 0 at the bottom


# ------------------------------------------------------------------------- ROS messages


def from_occupancy_grid(
    msg: Any,
    *,
    id: str = "map",
    unknown_probability: float = 0.5,
    max_tilt: float = MAX_TILT,
) -> wire.Grid:
    """A ``nav_msgs/OccupancyGrid`` message (rospy or rclpy, or any object with its
    attributes) as a grid.

    Parameters
    ----------
    msg : nav_msgs/OccupancyGrid
        ``msg.info.resolution`` (m), ``msg.info.width``, ``msg.info.height`` (cells),
        ``msg.info.origin.position.x, .y`` (m) and ``msg.info.origin.orientation``
        (a quaternion x, y, z, w: a rotation about z), ``msg.data`` (width*height
        int8 percent, -1 unknown, row-major from the origin's row; a sequence,
        ``array.array`` or numpy array; uint8 data and ``bytes`` are read as int8
        bytes, so 255 is -1).
    id : str
        The grid's name in requests and responses.
    unknown_probability : float
        Occupancy probability given to unknown (-1) cells, in [0, 1].
    max_tilt : float
        Largest tilt (rad) of the origin orientation out of the plane.

    Returns
    -------
    wire.Grid
        ``yaw`` is the origin's rotation about z. A float32 resolution (as messages
        carry it) is given its shortest decimal: 0.05, not 0.0500000007.

    Raises
    ------
    ValueError
        A missing attribute, sizes that do not match, values outside -1..100, an
        origin orientation that is not a rotation about z (each named).
    """
    info = _attribute(msg, "info", "msg")
    resolution = _float32_decimal(_number(_attribute(info, "resolution", "msg.info"), "msg.info"))
    if resolution <= 0:
        raise ValueError(f"msg.info.resolution must be positive (m per cell), got {resolution}")
    width, height = (
        _count(_attribute(info, name, "msg.info"), f"msg.info.{name}")
        for name in ("width", "height")
    )
    origin = _attribute(info, "origin", "msg.info")
    position = _attribute(origin, "position", "msg.info.origin")
    x, y = (
        _number(_attribute(position, axis, "msg.info.origin.position"), "msg.info.origin.position")
        for axis in "xy"
    )
    yaw = quaternion_to_yaw(
        _attribute(origin, "orientation", "msg.info.origin"),
        max_tilt=max_tilt,
        name="msg.info.origin.orientation",
    )
    data = _occupancy_data(_attribute(msg, "data", "msg"))
    if data.size != width * height:
        raise ValueError(
            f"msg.data has {data.size} values, but msg.info.width x height is "
            f"{width} x {height} = {width * height}"
        )
    return _grid(
        id=id,
        origin=(x, y),
        yaw=yaw,
        resolution=resolution,
        occupancy=data.reshape(height, width),
        unknown_probability=unknown_probability,
    )


def belief_from_pose_with_covariance(msg: Any) -> wire.GaussianBelief:
    """A planar (x, y, yaw) belief from a ``geometry_msgs/PoseWithCovariance``.

    Parameters
    ----------
    msg : geometry_msgs/PoseWithCovariance
        ``msg.pose.position`` (m), ``msg.pose.orientation`` (quaternion) and
        ``msg.covariance``: 36 numbers, the 6 x 6 covariance of (x, y, z, rotation
        about x, about y, about z) row-major, in m^2, m rad and rad^2. A message that
        holds one in ``.pose`` (``PoseWithCovarianceStamped``, ``nav_msgs/Odometry``)
        is accepted too.

    Returns
    -------
    wire.GaussianBelief
        ``mean`` [x, y, yaw] (yaw from the quaternion: the heading, the z angle of
        its z-y-x Euler angles, in (-pi, pi]); ``cov`` (3 x 3) the marginal of
        (x, y, yaw): rows and columns 0, 1 and 5 of the covariance.

    Raises
    ------
    ValueError
        A missing attribute, a covariance that is not 36 finite numbers, or whose
        (x, y, yaw) block is not symmetric positive semi-definite; a quaternion that
        is not of unit length.
    """
    name = "msg"
    if not hasattr(msg, "covariance") and hasattr(getattr(msg, "pose", None), "covariance"):
        msg, name = msg.pose, "msg.pose"  # PoseWithCovarianceStamped, Odometry
    pose = _attribute(msg, "pose", name)
    position = _attribute(pose, "position", f"{name}.pose")
    x, y = (
        _number(_attribute(position, axis, f"{name}.pose.position"), f"{name}.pose.position")
        for axis in "xy"
    )
    yaw = quaternion_to_yaw(
        _attribute(pose, "orientation", f"{name}.pose"), name=f"{name}.pose.orientation"
    )
    field = f"{name}.covariance"
    try:
        cov = np.asarray(_attribute(msg, "covariance", name), dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field} must be 36 numbers: {exc}") from exc
    if cov.size != 36 or not np.all(np.isfinite(cov)):
        raise ValueError(f"{field} must be 36 finite numbers (6 x 6 row-major), got {cov.size}")
    planar = cov.reshape(6, 6)[np.ix_([0, 1, 5], [0, 1, 5])]
    scale = max(1.0, float(np.abs(planar).max()))
    if not np.allclose(planar, planar.T, rtol=0.0, atol=1e-9 * scale):
        raise ValueError(f"{field}: the (x, y, yaw) block is not symmetric: {planar.tolist()}")
    planar = (planar + planar.T) / 2.0
    smallest = float(np.linalg.eigvalsh(planar)[0])
    if smallest < -1e-9 * scale:
        raise ValueError(
            f"{field}: the (x, y, yaw) block is not positive semi-definite (smallest "
            f"eigenvalue {smallest:.3g})"
        )
    return wire.GaussianBelief(mean=[x, y, yaw], cov=planar.tolist())


def quaternion_to_yaw(q: Any, *, max_tilt: float | None = None, name: str = "orientation") -> float:
    """The rotation about z (rad) of a quaternion.

    Parameters
    ----------
    q : object with x, y, z, w, or a sequence (x, y, z, w)
        ROS's order: the vector part first.
    max_tilt : float, optional
        When given, refuse a rotation that tilts the z axis by more than this (rad):
        one that is not a rotation about z alone.
    name : str
        The field named in error messages.

    Returns
    -------
    float
        ``atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))`` of the normalised quaternion, in
        (-pi, pi]: the yaw of its z-y-x Euler angles (``2 atan2(z, w)`` when x = y = 0).

    Raises
    ------
    ValueError
        Non-finite components, a norm further than 1e-3 from 1 (an all-zero, unset
        quaternion included: the identity is (0, 0, 0, 1)), or a tilt above
        ``max_tilt``.
    """
    if isinstance(q, Sequence) or isinstance(q, np.ndarray):
        if len(q) != 4:
            raise ValueError(f"{name} must be 4 numbers (x, y, z, w), got {len(q)}")
        parts = [_number(v, name) for v in q]
    else:
        parts = [_number(_attribute(q, axis, name), name) for axis in "xyzw"]
    norm = math.sqrt(sum(v * v for v in parts))
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        raise ValueError(
            f"{name} must be a unit quaternion (x, y, z, w), got norm {norm:.6g}"
            + (" (all zeros: the identity is x=y=z=0, w=1)" if norm == 0 else "")
        )
    x, y, z, w = (v / norm for v in parts)
    if max_tilt is not None:
        # The angle between the rotated and the original z axis: cos = 1 - 2 (x^2 + y^2).
        tilt = 2.0 * math.asin(min(1.0, math.hypot(x, y)))
        if tilt > max_tilt:
            raise ValueError(
                f"{name} is not a rotation about z: it tilts the z axis by {tilt:.3g} rad "
                f"(more than {max_tilt:g})"
            )
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


# ------------------------------------------------------------------------------ helpers


def _grid(
    *,
    id: str,
    origin: tuple[float, float],
    yaw: float,
    resolution: float,
    occupancy: npt.NDArray[np.integer[Any]],
    unknown_probability: float,
) -> wire.Grid:
    """The wire grid of an occupancy array (height, width), row 0 at the origin."""
    height, width = occupancy.shape
    return wire.Grid(
        id=id,
        origin=list(origin),
        yaw=yaw,
        resolution=resolution,
        width=width,
        height=height,
        occupancy=occupancy.ravel().tolist(),
        unknown_probability=unknown_probability,
    )


def _attribute(obj: Any, attr: str, owner: str) -> Any:
    try:
        return getattr(obj, attr)
    except AttributeError:
        raise ValueError(f"{owner} has no '{attr}' (is it the right message type?)") from None


def _number(value: Any, field: str) -> float:
    """A finite real number (an int or float, numpy's too; not a bool or a string)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
        raise ValueError(f"{field} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{field} must be finite, got {number}")
    return number


def _count(value: Any, field: str) -> int:
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer) or value <= 0:
        raise ValueError(f"{field} must be a positive whole number, got {value!r}")
    return int(value)


def _float32_decimal(value: float) -> float:
    """The shortest decimal of a float32 value (0.05 for 0.0500000007), else ``value``:
    message resolutions are float32, their maps' YAML files decimals."""
    single = np.float32(value)
    return float(str(single)) if float(single) == value else value


def _occupancy_data(data: Any) -> npt.NDArray[np.int8]:
    """``msg.data`` as a flat int8 array, its values checked to be -1..100."""
    if isinstance(data, bytes | bytearray | memoryview):
        array = np.frombuffer(data, dtype=np.uint8)
    else:
        try:
            array = np.asarray(data)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"msg.data must be a sequence of int8: {exc}") from exc
    if array.ndim != 1:
        raise ValueError(f"msg.data must be flat (width*height values), got shape {array.shape}")
    if array.dtype == np.uint8:
        array = array.view(np.int8)  # the wire's bytes: 255 is -1
    elif array.size and array.dtype.kind not in "iu":
        raise ValueError(f"msg.data must hold integers (int8 -1..100), got {array.dtype}")
    bad = np.flatnonzero((array < UNKNOWN) | (array > OCCUPIED))
    if bad.size:
        raise ValueError(
            f"msg.data: {bad.size} values outside -1..100 (the first, at index {bad[0]}, "
            f"is {array[bad[0]]}); OccupancyGrid data is int8 percent, -1 for unknown"
        )
    return array.astype(np.int8)


_PNM_MAGIC = {b"P2": (1, False), b"P3": (3, False), b"P5": (1, True), b"P6": (3, True)}


def _read_image(path: Path) -> npt.NDArray[np.uint8]:
    """An image file as uint8 (H, W, C), rows from the top; PGM/PPM here, others by Pillow."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read the map image {path}: {exc.strerror}") from exc
    if raw[:2] in _PNM_MAGIC:
        return _parse_pnm(raw)
    try:
        from PIL import Image
    except ImportError:
        raise ImportError(
            f"reading {path.name} needs Pillow, the occrisk[ros] extra: {EXTRA} "
            "(PGM maps, as map_saver writes them, need nothing extra)"
        ) from None
    try:
        return _pillow_pixels(Image.open(path))
    except OSError as exc:  # not an image, or a broken one
        raise ValueError(f"cannot read the map image {path}: {exc}") from exc


def _pillow_pixels(image: Any) -> npt.NDArray[np.uint8]:
    """A Pillow image as uint8 (H, W, C) with the colours it shows."""
    with image as img:
        if img.mode == "I" or img.mode.startswith("I;16"):  # 16-bit grey
            wide = np.asarray(img).astype(np.int64)
            if wide.size and (wide.min() < 0 or wide.max() > 65535):
                raise ValueError(f"image mode {img.mode} is not 8- or 16-bit")
            return (wide >> 8).astype(np.uint8)  # cut to 8 bits, as SDL_image does
        if img.mode in ("L", "LA", "RGB", "RGBA") and "transparency" not in img.info:
            return np.asarray(img)
        # a palette, a bitmap, CMYK, a transparent colour: the colours the image shows
        alpha = "transparency" in img.info or "A" in img.mode
        return np.asarray(img.convert("RGBA" if alpha else "RGB"))


def _parse_pnm(raw: bytes) -> npt.NDArray[np.uint8]:
    """A PGM (P2, P5) or PPM (P3, P6) image as uint8 (H, W, C); a maxval other than 255
    is rescaled to 0..255."""
    channels, binary = _PNM_MAGIC[raw[:2]]
    fields: list[int] = []
    pos = 2
    header = re.compile(rb"\s+|#[^\r\n]*|(\d+)")
    while len(fields) < 3:
        match = header.match(raw, pos)
        if match is None or match.end() == pos:
            raise ValueError(f"malformed PNM header near byte {pos}")
        if match.group(1) is not None:
            fields.append(int(match.group(1)))
        pos = match.end()
    width, height, maxval = fields
    if width <= 0 or height <= 0 or not 0 < maxval < 65536:
        raise ValueError(f"PNM header: width {width}, height {height}, maxval {maxval}")
    count = width * height * channels
    if binary:
        if pos >= len(raw) or not raw[pos : pos + 1].isspace():
            raise ValueError("PNM header must end in one whitespace character")
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        body = raw[pos + 1 : pos + 1 + count * dtype.itemsize]
        if len(body) < count * dtype.itemsize:
            raise ValueError(f"PNM data truncated: {len(body)} of {count * dtype.itemsize} bytes")
        values = np.frombuffer(body, dtype=dtype).astype(np.int64)
    else:
        text = re.sub(rb"#[^\r\n]*", b" ", raw[pos:]).split()
        if len(text) < count:
            raise ValueError(f"PNM data truncated: {len(text)} of {count} values")
        try:
            values = np.array([int(v) for v in text[:count]], dtype=np.int64)
        except ValueError:
            raise ValueError("PNM data must be whole numbers") from None
    if values.max() > maxval:
        raise ValueError(f"PNM value {values.max()} above its maxval {maxval}")
    if maxval != 255:
        values = (values * 255 + maxval // 2) // maxval  # intensity = value / maxval
    return values.astype(np.uint8).reshape(height, width, channels)


_INT = re.compile(r"[-+]?\d+")
_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")
_BOOLS = {"true": True, "yes": True, "on": True, "false": False, "no": False, "off": False}


def _read_map_yaml(path: Path) -> dict[str, Any]:
    """map_server's YAML: flat ``key: value`` lines; values are numbers, booleans,
    (quoted) strings or lists of numbers, in flow ``[x, y, yaw]`` or block (``- x``)
    style. Anything else is refused with its line number."""
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise ValueError(f"cannot read the map YAML {path}: {exc.strerror}") from exc
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a text (YAML) file") from None
    meta: dict[str, Any] = {}
    block: str | None = None  # the key whose "- item" lines follow
    for number, line in enumerate(lines, 1):
        where = f"{path}:{number}"
        text = _strip_comment(line).rstrip()
        if not text.strip() or text.strip() in ("---", "...") or text.startswith("%"):
            continue
        item = re.fullmatch(r"\s*-\s+(.*)", text)
        if item and block is not None:
            meta[block].append(_scalar(item.group(1), where))
            continue
        pair = re.fullmatch(r"([A-Za-z_][\w.-]*)\s*:(?:\s+(.*))?", text)
        if pair is None:
            raise ValueError(f"{where}: expected 'key: value', got {line.strip()!r}")
        key, value = pair.group(1), (pair.group(2) or "").strip()
        if key in meta:
            raise ValueError(f"{where}: '{key}' is given twice")
        block = None
        if not value:
            meta[key], block = [], key
        elif value.startswith("["):
            if not value.endswith("]"):
                raise ValueError(f"{where}: unterminated list {value!r}")
            inner = value[1:-1].strip()
            meta[key] = [_scalar(v.strip(), where) for v in inner.split(",")] if inner else []
        else:
            meta[key] = _scalar(value, where)
    return meta


def _strip_comment(line: str) -> str:
    """The line without its ``#`` comment (one at the start or after a space, outside quotes)."""
    quote = ""
    for i, char in enumerate(line):
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i]
    return line


def _scalar(text: str, where: str) -> Any:
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    if _INT.fullmatch(text):
        return int(text)
    if _FLOAT.fullmatch(text):
        return float(text)
    if text.lower() in _BOOLS:
        return _BOOLS[text.lower()]
    if text[:1] in "[{&*!|>'\"":
        raise ValueError(f"{where}: unsupported YAML value {text!r}")
    return text
