"""Write the example map ``room.pgm`` + ``room.yaml`` (map_server's format).

A 6 x 4 m room at 5 cm per pixel (120 x 80 pixels): 10 cm walls on every side, an
inner wall at 4 m with a 1 m doorway, a 40 cm square pillar beside the way to the
door, and an unexplored (unknown) corner beyond it. Pixels use map_saver's values:
254 free, 0 occupied, 205 unknown, which its thresholds (0.65, 0.196) read back as
0, 100 and -1. The origin (the lower-left corner) is at (-1, -0.5) m, yaw 0.

    .venv/bin/python examples/maps/make_map.py [OUTPUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

RESOLUTION = 0.05  # m per pixel
SIZE = (6.0, 4.0)  # m along x and y
ORIGIN = (-1.0, -0.5, 0.0)  # x (m), y (m), yaw (rad) of the lower-left corner
FREE, OCCUPIED, UNKNOWN = 254, 0, 205  # map_saver's pixel values
WALL = 0.1  # m
#: Rectangles (x0, x1, y0, y1) in metres from the lower-left corner, painted in order.
FEATURES = (
    ("inner wall", (4.0, 4.1, 0.0, 4.0), OCCUPIED),
    ("doorway", (4.0, 4.1, 1.5, 2.5), FREE),
    ("pillar", (1.8, 2.2, 1.2, 1.6), OCCUPIED),
    ("unexplored corner", (5.0, 5.9, 2.8, 3.9), UNKNOWN),
)
YAML = """\
image: {image}
mode: trinary
resolution: {resolution}
origin: [{x}, {y}, {yaw}]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
"""


def room() -> np.ndarray:
    """The map as uint8 pixels (height, width), row 0 at the bottom (the origin's side)."""
    width, height = (round(side / RESOLUTION) for side in SIZE)
    x = (np.arange(width) + 0.5) * RESOLUTION  # cell centres
    y = (np.arange(height) + 0.5) * RESOLUTION
    pixels = np.full((height, width), FREE, dtype=np.uint8)
    border = (x[None, :] < WALL) | (x[None, :] > SIZE[0] - WALL)
    border = border | (y[:, None] < WALL) | (y[:, None] > SIZE[1] - WALL)
    pixels[border] = OCCUPIED
    for _, (x0, x1, y0, y1), value in FEATURES:
        inside = ((x0 < x) & (x < x1))[None, :] & ((y0 < y) & (y < y1))[:, None]
        pixels[inside] = value
    return pixels


def write(directory: Path, name: str = "room") -> tuple[Path, Path]:
    """Write ``name.pgm`` (binary P5, top row first) and ``name.yaml`` into ``directory``."""
    pixels = room()[::-1]  # an image's first row is the top of the map
    pgm = directory / f"{name}.pgm"
    height, width = pixels.shape
    header = f"P5\n# occrisk example map: examples/maps/make_map.py\n{width} {height}\n255\n"
    pgm.write_bytes(header.encode() + pixels.tobytes())
    yaml = directory / f"{name}.yaml"
    x, y, yaw = ORIGIN
    yaml.write_text(YAML.format(image=pgm.name, resolution=RESOLUTION, x=x, y=y, yaw=yaw))
    return pgm, yaml


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent
    for path in write(out):
        print(path)
