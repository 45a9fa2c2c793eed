"""A site's map as Nav2's ``map_server`` saves it: a YAML file and a PGM or PNG image (no ROS).

The YAML keys are those of ``nav2_map_server`` (``map_io``): ``image`` (a path relative to the
YAML file), ``resolution`` (metres per pixel), ``origin`` (``[x, y, yaw]`` of the image's
lower-left pixel in the ``map`` frame; only ``yaw = 0`` is supported), ``negate``,
``occupied_thresh``, ``free_thresh`` and the optional ``mode`` (``trinary``, the default;
``scale`` and ``raw`` read the same for free and occupied cells).  As ``map_server`` does, each
pixel's shade is the mean of its colour channels scaled to [0, 1] (alpha ignored) and its
occupancy ``p = 1 - shade`` (``negate: 1``: ``p = shade``; ``raw``: the pixel value / 100, above
100 unknown); ``p > occupied_thresh`` is occupied, ``p < free_thresh`` free, anything else
unknown.  One pixel is one grid cell, image row 0 the northern row (:mod:`.georef`), and only
free cells are free: occupied and unknown cells are obstacles.

PGM images (``P5`` binary and ``P2`` text, 8 or 16 bit) are read here; PNG and other formats
with Pillow (installed with matplotlib).  Every problem with the file is one
:class:`~activeclass_ros.core.model.ModelError` line naming it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..core.model import ModelError
from .georef import Georeference

#: The ``mode`` values of ``map_server``.
MODES = ("trinary", "scale", "raw")
REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")


@dataclass(frozen=True)
class SiteMap:
    """A loaded map: which cells are obstacles (occupied or unknown) and where the grid lies."""

    path: Path
    blocked: np.ndarray  # (rows, cols) bool, row 0 north
    georeference: Georeference


def load_nav2_map(path: str | Path) -> SiteMap:
    """Read a ``map_server`` YAML file and its image (see the module docstring)."""
    path = Path(path)
    where = f"map_file {str(path)!r}"
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as err:
        raise ModelError(f"{where}: cannot read ({err.strerror or err})") from None
    except UnicodeDecodeError:
        raise ModelError(f"{where}: not a map_server YAML file (not text; give the .yaml, not the image)") from None
    except yaml.YAMLError as err:
        raise ModelError(f"{where}: not valid YAML: {getattr(err, 'problem', err)}") from None
    if not isinstance(data, dict):
        raise ModelError(f"{where}: not a map_server map (the top level must be a mapping)")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise ModelError(f"{where}: not a map_server map: missing {', '.join(missing)}")
    resolution = _number(data, "resolution", where)
    origin = data["origin"]
    if (not isinstance(origin, list) or len(origin) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in origin)):
        raise ModelError(f"{where}: origin {origin!r} must be [x, y, yaw] (three numbers)")
    if origin[2] != 0:
        raise ModelError(f"{where}: origin yaw {origin[2]!r}: only maps aligned with the map frame (yaw 0) are supported")
    occupied, free = _number(data, "occupied_thresh", where), _number(data, "free_thresh", where)
    if not 0 <= free <= occupied <= 1:
        raise ModelError(f"{where}: need 0 <= free_thresh ({free:g}) <= occupied_thresh ({occupied:g}) <= 1")
    if data["negate"] not in (0, 1, True, False):
        raise ModelError(f"{where}: negate {data['negate']!r} must be 0 or 1")
    mode = data.get("mode", "trinary")
    if mode not in MODES:
        raise ModelError(f"{where}: mode {mode!r} must be one of {', '.join(MODES)}")
    if not isinstance(data["image"], str) or not data["image"]:
        raise ModelError(f"{where}: image {data['image']!r} must be a file name")
    image_path = (path.parent / data["image"]).resolve()
    values, maxval = read_image(image_path)
    if mode == "raw":
        occupancy = np.where(values <= 100, values / 100.0, np.nan)
    else:
        shade = values / maxval
        occupancy = shade if data["negate"] else 1.0 - shade
    is_free = occupancy < free  # NaN (unknown) compares false
    georef = Georeference(resolution, (float(origin[0]), float(origin[1])), *values.shape)
    return SiteMap(path.resolve(), ~is_free, georef)


def _number(data: dict, key: str, where: str) -> float:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ModelError(f"{where}: {key} {value!r} is not a finite number")
    if key == "resolution" and value <= 0:
        raise ModelError(f"{where}: resolution {value!r} must be positive (metres per pixel)")
    return float(value)


def read_image(path: Path) -> tuple[np.ndarray, int]:
    """``(values, maxval)``: the image's grey values ``(rows, cols)`` as floats (colour: the mean of the
    channels) and the largest possible value."""
    where = f"map image {str(path)!r}"
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise ModelError(f"{where}: cannot read ({err.strerror or err})") from None
    if raw[:2] in (b"P5", b"P2"):
        return _read_pgm(raw, where)
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError:
        raise ModelError(f"{where}: not a PGM file, and reading other images needs Pillow (not installed)") from None
    try:
        with Image.open(path) as image:
            image.load()
            bands = image.getbands()
            array = np.asarray(image, dtype=float)
    except (UnidentifiedImageError, OSError, ValueError) as err:
        raise ModelError(f"{where}: not an image Pillow can read ({err})") from None
    if array.ndim == 3:
        colour = [i for i, band in enumerate(bands) if band != "A"]
        array = array[:, :, colour].mean(axis=2)
    maxval = 65535 if image.mode.startswith("I;16") else (1 if image.mode == "1" else 255)
    if array.size == 0:
        raise ModelError(f"{where}: the image has no pixels")
    return array, maxval


def _read_pgm(raw: bytes, where: str) -> tuple[np.ndarray, int]:
    """A ``P5`` (binary) or ``P2`` (text) PGM: the header's width, height and maxval, then the pixels."""
    fields: list[bytes] = []
    pos = 2
    while len(fields) < 3:
        while pos < len(raw) and raw[pos:pos + 1].isspace():
            pos += 1
        if raw[pos:pos + 1] == b"#":  # a comment, to the end of the line
            end = raw.find(b"\n", pos)
            pos = len(raw) if end < 0 else end + 1
            continue
        start = pos
        while pos < len(raw) and not raw[pos:pos + 1].isspace():
            pos += 1
        if start == pos:
            raise ModelError(f"{where}: PGM header cut short (width, height, maxval)")
        fields.append(raw[start:pos])
    try:
        width, height, maxval = (int(f) for f in fields)
    except ValueError:
        raise ModelError(f"{where}: PGM header {b' '.join(fields)!r} is not three integers") from None
    if width < 1 or height < 1 or not 0 < maxval < 65536:
        raise ModelError(f"{where}: PGM size {width}x{height}, maxval {maxval}: need at least 1x1 and 1..65535")
    if raw[:2] == b"P2":
        try:
            values = np.array(raw[pos:].split(), dtype=np.int64)
        except ValueError:
            raise ModelError(f"{where}: P2 pixel values are not integers") from None
        body = values[:width * height]
    else:
        pos += 1  # the single whitespace after maxval
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype("u1")
        body = np.frombuffer(raw[pos:pos + width * height * dtype.itemsize], dtype=dtype)
    if body.size != width * height:
        raise ModelError(f"{where}: {body.size} pixels, the header says {width}x{height} = {width * height}")
    if body.max() > maxval:
        raise ModelError(f"{where}: a pixel value {int(body.max())} is above maxval {maxval}")
    return body.reshape(height, width).astype(float), maxval
