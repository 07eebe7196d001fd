"""ROS map_server maps: the YAML (parsed by PyYAML), the PGM image, and the occupancy grid they make.

A map is a YAML file with the fields of ROS map_server:

    image: lab.pgm              # the image, relative to the YAML file (P5 binary or P2 ascii PGM)
    resolution: 0.05            # m per cell
    origin: [0.0, 0.0, 0.0]     # world pose (x, y, yaw) of the lower-left pixel; yaw must be 0
    negate: 0                   # 1: white is occupied
    occupied_thresh: 0.65       # occupancy probability above which a cell blocks
    free_thresh: 0.196          # ... below which it is free (between: unknown)
    mode: trinary               # optional: trinary (default), scale or raw

Every field is checked (type, range, unknown keys, duplicate keys), and the image is limited in
bytes, in cells and in the obstacle edges it makes, so that a huge or pathological map is refused
up front with one ConfigError naming the field, never read until memory runs out. The image's
first row is the top of the map; the grid's row 0 is its lowest y.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from swarmd.errors import ConfigError
from swarmd.files import KIB, MIB, read_bytes, read_text

MAPS_DIR = Path(__file__).resolve().parent / "maps"
EXAMPLE_MAP = MAPS_DIR / "lab.yaml"

#: a map_server YAML is seven lines; 64 KiB leaves room for any comment
MAP_YAML_LIMIT = 64 * KIB
#: 2048 x 2048 cells: 102 m x 102 m at 5 cm per cell, larger than any arena a swarm of small
#: robots drives in, and a grid of 4 M cells (a few MB as bool, as float during thresholding)
MAX_MAP_CELLS = 2048 * 2048
#: the largest such image: 16-bit P5 is 8 MiB, ascii P2 up to about 6 bytes a pixel plus comments
MAP_IMAGE_LIMIT = 32 * MIB
#: obstacle edges (merged runs of cell boundaries). Collisions and the laser test robots against
#: these segments every tick ((robots x segments x 2) floats: 16 MB for 10 robots at this limit);
#: a noise-like map of 300 x 300 cells already makes 45 000, a real floor plan a few thousand.
MAX_MAP_SEGMENTS = 100_000

MAP_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode")
REQUIRED_KEYS = ("image", "resolution", "origin", "occupied_thresh", "free_thresh")
MODES = ("trinary", "scale", "raw")


# --------------------------------------------------------------------------------------------
# YAML


class _MapLoader(yaml.SafeLoader):
    """PyYAML's safe loader with two changes: a duplicate key is an error (YAML says keys are
    unique; PyYAML would keep the last silently), and numbers in exponent form without a dot
    (`1e-2`) are floats, as in YAML 1.2 and in map_server's yaml-cpp (YAML 1.1 reads a string)."""


def _no_duplicates(loader: _MapLoader, node: yaml.MappingNode, deep: bool = False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if isinstance(key, (str, int, float, bool)) and key in seen:
            raise ConfigError(f"map.{key}", None, f"appears twice (line {key_node.start_mark.line + 1})")
        seen.add(key if isinstance(key, (str, int, float, bool)) else id(key))
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_MapLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _no_duplicates)
_MapLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def read_map_yaml(path: str | Path) -> dict:
    """Parse a map_server YAML into a dict; refuses what is not a mapping of plain values."""
    text = read_text(path, "arena.map", MAP_YAML_LIMIT)
    try:
        data = yaml.load(text, Loader=_MapLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError("arena.map", str(path), f"not valid YAML ({exc.problem or exc.context}{where})") from None
    except yaml.YAMLError as exc:
        raise ConfigError("arena.map", str(path), f"not valid YAML ({type(exc).__name__})") from None
    if not isinstance(data, dict):
        raise ConfigError("arena.map", str(path), "a map_server YAML is a mapping of 'key: value' lines")
    return data


def _number(key: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"map.{key}", v, "must be a finite number")
    return float(v)


@dataclass(frozen=True)
class MapMeta:
    """The checked fields of a map_server YAML."""

    image: Path
    resolution: float
    origin: tuple[float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str


def check_map_meta(meta: dict, yaml_path: Path) -> MapMeta:
    """Every field of a parsed map YAML checked; ConfigError names map.<field> and the value."""
    unknown = sorted(str(k) for k in meta if k not in MAP_KEYS)
    if unknown:
        raise ConfigError(f"map.{unknown[0]}", meta.get(unknown[0]),
                          f"unknown map_server key (the keys are {', '.join(MAP_KEYS)})")
    for key in REQUIRED_KEYS:
        if key not in meta:
            raise ConfigError(f"map.{key}", None, f"missing in {yaml_path}")
    res = meta["resolution"]
    if isinstance(res, bool) or not isinstance(res, (int, float)) or not (math.isfinite(res) and res > 0):
        raise ConfigError("map.resolution", res, "must be a number > 0 (m/cell)")
    origin = meta["origin"]
    if not isinstance(origin, list) or len(origin) != 3 or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in origin
    ):
        raise ConfigError("map.origin", origin, "must be [x, y, yaw], three finite numbers")
    if origin[2] != 0:
        raise ConfigError("map.origin", origin, "a rotated map (yaw != 0) is not supported")
    negate = meta.get("negate", 0)
    if isinstance(negate, float) or negate not in (0, 1, True, False):
        raise ConfigError("map.negate", negate, "must be 0 or 1")
    thresholds = {}
    for key in ("occupied_thresh", "free_thresh"):
        v = _number(key, meta[key])
        if not 0 <= v <= 1:
            raise ConfigError(f"map.{key}", meta[key], "must be a number in [0, 1]")
        thresholds[key] = v
    if thresholds["free_thresh"] > thresholds["occupied_thresh"]:
        raise ConfigError("map.free_thresh", thresholds["free_thresh"], "must be <= occupied_thresh")
    mode = meta.get("mode", "trinary")
    if mode not in MODES:
        raise ConfigError("map.mode", mode, f"must be {', '.join(MODES[:-1])} or {MODES[-1]}")
    img_name = meta["image"]
    if not isinstance(img_name, str) or not img_name.strip():
        raise ConfigError("map.image", img_name, "must be a file name")
    img_path = Path(img_name) if Path(img_name).is_absolute() else yaml_path.parent / img_name
    return MapMeta(img_path, float(res), (float(origin[0]), float(origin[1])), bool(negate),
                   thresholds["occupied_thresh"], thresholds["free_thresh"], mode)


# --------------------------------------------------------------------------------------------
# PGM (netpbm grey map), P5 and P2
#
# Hand-written on purpose: Pillow (already installed with matplotlib) reads PGM but rescales every
# image to 8 or 16 bits and drops maxval, which map_server's "raw" mode (the pixel is the
# occupancy in percent) and exact thresholds need. The format is a header of four numbers.

_HEADER = ("width", "height", "maxval")


def read_pgm(path: str | Path) -> np.ndarray:
    """Read a P5 (binary) or P2 (ascii) PGM into a (rows, cols) uint16 array (row 0 = top)."""
    img, _ = read_pgm_with_maxval(path)
    return img


def read_pgm_with_maxval(path: str | Path, field: str = "map.image") -> tuple[np.ndarray, int]:
    """(image, maxval) of a P5 or P2 PGM; a malformed, huge or truncated file raises ConfigError.

    The size is checked from the header (cells) before any pixel is decoded."""
    data = read_bytes(path, field, MAP_IMAGE_LIMIT)
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        raise ConfigError(f"{field}.magic", magic.decode("latin-1"), "a PGM starts with P5 or P2")
    # header: magic, width, height, maxval, separated by whitespace, '#' comments to end of line
    pos = 2
    fields: list[int] = []
    while len(fields) < 3:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if pos < len(data) and data[pos : pos + 1] == b"#":
            while pos < len(data) and data[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace() and data[pos : pos + 1] != b"#":
            pos += 1
        tok = data[start:pos]
        name = _HEADER[len(fields)]
        if not tok:
            raise ConfigError(f"{field}.{name}", None, "PGM header ends early")
        if len(tok) > 12 or not tok.isdigit():
            raise ConfigError(f"{field}.{name}", tok[:20].decode("latin-1"), "not an integer")
        val = int(tok)
        if val <= 0 or (name == "maxval" and val > 65535):
            raise ConfigError(f"{field}.{name}", val, "out of range" + (" (1..65535)" if name == "maxval" else ""))
        fields.append(val)
    width, height, maxval = fields
    n = width * height
    if n > MAX_MAP_CELLS:
        raise ConfigError(f"{field}.cells", f"{width}x{height}",
                          f"{n} cells, more than the {MAX_MAP_CELLS} allowed (2048 x 2048)")
    if magic == b"P5":
        pos += 1  # exactly one whitespace byte after maxval
        itemsize = 1 if maxval < 256 else 2
        raw = data[pos : pos + n * itemsize]
        if len(raw) != n * itemsize:
            raise ConfigError(f"{field}.pixels", len(raw) // itemsize, f"expected {n} pixels ({width}x{height})")
        arr = np.frombuffer(raw, dtype=np.uint8 if itemsize == 1 else ">u2").astype(np.uint16)
    else:
        body = re.sub(rb"#[^\n\r]*", b" ", data[pos:])
        toks = body.split()
        if len(toks) < n:
            raise ConfigError(f"{field}.pixels", len(toks), f"expected {n} pixels ({width}x{height})")
        toks = toks[:n]
        if not all(t.isdigit() and len(t) <= 5 for t in toks):
            bad = next(t for t in toks if not (t.isdigit() and len(t) <= 5))
            raise ConfigError(f"{field}.pixels", bad[:20].decode("latin-1"), "P2 pixels are integers 0..65535")
        arr = np.array(toks, dtype=np.int64)
    if int(arr.max(initial=0)) > maxval:
        raise ConfigError(f"{field}.pixels", int(arr.max()), f"pixel above maxval {maxval}")
    return arr.astype(np.uint16).reshape(height, width), maxval


def write_pgm(path: str | Path, image: np.ndarray, binary: bool = True, maxval: int = 255) -> None:
    """Write a (rows, cols) array as P5 (binary) or P2 (ascii) PGM."""
    img = np.asarray(image)
    h, w = img.shape
    if binary:
        header = f"P5\n# written by swarmd sim\n{w} {h}\n{maxval}\n".encode()
        dtype = np.uint8 if maxval < 256 else ">u2"
        Path(path).write_bytes(header + img.astype(dtype).tobytes())
    else:
        lines = [f"P2\n# written by swarmd sim\n{w} {h}\n{maxval}"]
        lines += [" ".join(str(int(v)) for v in row) for row in img]
        Path(path).write_text("\n".join(lines) + "\n")


# --------------------------------------------------------------------------------------------
# The occupancy grid


@dataclass(frozen=True)
class OccupancyGrid:
    """occupied[r, c] is True where cell (r, c) blocks; row 0 is the lowest y (flipped from PGM)."""

    occupied: np.ndarray  # (rows, cols) bool, row index grows with y
    resolution: float  # m per cell
    origin: tuple[float, float]  # world (x, y) of the lower-left corner of cell (0, 0)

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.atleast_2d(xy)
        c = np.floor((xy[:, 0] - self.origin[0]) / self.resolution).astype(np.int64)
        r = np.floor((xy[:, 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return r, c

    def occupied_at(self, xy: np.ndarray) -> np.ndarray:
        r, c = self.cell_of(xy)
        rows, cols = self.occupied.shape
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        out = np.zeros(len(r), dtype=bool)
        out[inside] = self.occupied[r[inside], c[inside]]
        return out

    def _edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Boolean edge maps between occupied and free cells (the outside counts as free):
        horizontal (rows+1, cols) and vertical (rows, cols+1)."""
        occ = self.occupied
        rows, cols = occ.shape
        pad = np.zeros((rows + 2, cols + 2), dtype=bool)
        pad[1:-1, 1:-1] = occ
        hdiff = pad[1:, 1:-1] != pad[:-1, 1:-1]
        vdiff = pad[1:-1, 1:] != pad[1:-1, :-1]
        return hdiff, vdiff

    def segment_count(self) -> int:
        """How many segments boundary_segments() makes (runs of edges), counted without making them."""
        hdiff, vdiff = self._edges()
        h = np.count_nonzero(hdiff[:, 0]) + np.count_nonzero(hdiff[:, 1:] & ~hdiff[:, :-1])
        v = np.count_nonzero(vdiff[0, :]) + np.count_nonzero(vdiff[1:, :] & ~vdiff[:-1, :])
        return int(h + v)

    def boundary_segments(self) -> np.ndarray:
        """Edges between occupied and free cells, merged into maximal straight runs: (S, 4)."""
        rows, cols = self.occupied.shape
        res = self.resolution
        ox, oy = self.origin
        hdiff, vdiff = self._edges()
        segs = []
        # horizontal edges: between padded rows i and i+1 (world y = oy + i*res)
        for i in range(rows + 1):
            for start, stop in _runs(hdiff[i]):
                y = oy + i * res
                segs.append((ox + start * res, y, ox + stop * res, y))
        for j in range(cols + 1):
            for start, stop in _runs(vdiff[:, j]):
                x = ox + j * res
                segs.append((x, oy + start * res, x, oy + stop * res))
        return np.array(segs, dtype=float).reshape(-1, 4)


def _runs(mask: np.ndarray):
    """(start, stop) index pairs of the True runs of a 1-D bool array."""
    if not mask.any():
        return []
    m = np.concatenate(([False], mask, [False])).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def resolve_map_path(path: str | Path) -> Path:
    """A map path as given, else the same name under sim/maps/."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    alt = MAPS_DIR / p
    if alt.exists():
        return alt
    alt = MAPS_DIR / p.name
    return alt if alt.exists() else p


def load_map(path: str | Path, unknown_is_occupied: bool = True) -> OccupancyGrid:
    """Load a ROS map_server YAML + PGM pair into an OccupancyGrid (every field and limit checked)."""
    ypath = resolve_map_path(path)
    meta = check_map_meta(read_map_yaml(ypath), ypath)
    img, maxval = read_pgm_with_maxval(meta.image)
    if meta.mode == "raw":
        # raw: the pixel value is the occupancy in percent (0..100), as map_server does
        occ_p = img.astype(float) / 100.0
    else:
        v = img.astype(float) / maxval
        occ_p = v if meta.negate else 1.0 - v
    occupied = occ_p > meta.occupied_thresh
    free = occ_p < meta.free_thresh
    if unknown_is_occupied:
        occupied = occupied | ~free
    grid = OccupancyGrid(occupied=np.ascontiguousarray(occupied[::-1]), resolution=meta.resolution,
                         origin=meta.origin)
    n = grid.segment_count()
    if n > MAX_MAP_SEGMENTS:
        raise ConfigError("map.image", str(meta.image),
                          f"makes {n} obstacle edges, more than the {MAX_MAP_SEGMENTS} the simulator "
                          "tests every tick (a noise-like image?)")
    return grid
