"""Write the example ROS map shipped as sim/maps/lab.yaml + lab.pgm (run: python sim/maps/generate_lab.py).

An 8 m x 6 m room at 5 cm per cell, drawn the way map_server images are: 254 free, 0 occupied,
205 unknown; row 0 of the image is the top (largest y) of the map. It holds a 10 cm outer
wall, a 1.2 m x 0.6 m table, a 0.3 m pillar, and an unknown (never scanned) 1 m x 1 m corner.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from sim.arena import write_pgm  # noqa: E402

RES = 0.05
W_M, H_M = 8.0, 6.0
FREE, OCCUPIED, UNKNOWN = 254, 0, 205


def lab_image() -> np.ndarray:
    """(rows, cols) uint8 image in map_server orientation (row 0 = top)."""
    cols, rows = int(round(W_M / RES)), int(round(H_M / RES))
    grid = np.full((rows, cols), FREE, dtype=np.uint8)  # indexed [row from bottom, col]

    def box(x0, x1, y0, y1, value):
        grid[int(round(y0 / RES)) : int(round(y1 / RES)), int(round(x0 / RES)) : int(round(x1 / RES))] = value

    box(0.0, W_M, 0.0, 0.1, OCCUPIED)
    box(0.0, W_M, H_M - 0.1, H_M, OCCUPIED)
    box(0.0, 0.1, 0.0, H_M, OCCUPIED)
    box(W_M - 0.1, W_M, 0.0, H_M, OCCUPIED)
    box(4.0, 5.2, 2.0, 2.6, OCCUPIED)  # table
    box(2.0, 2.3, 4.0, 4.3, OCCUPIED)  # pillar
    box(6.9, 7.9, 4.9, 5.9, UNKNOWN)  # unexplored corner
    return grid[::-1]


def main() -> None:
    write_pgm(HERE / "lab.pgm", lab_image(), binary=True)
    (HERE / "lab.yaml").write_text(
        "# Example map in ROS map_server format, written by sim/maps/generate_lab.py\n"
        "image: lab.pgm\n"
        f"resolution: {RES}\n"
        "origin: [0.0, 0.0, 0.0]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
    )


if __name__ == "__main__":
    main()
