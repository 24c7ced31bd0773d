"""The marker map: which ArUco markers hang where (the installer's file, docs/MARKERS.md).

A TOML file (format 1)::

    format = 1
    name = "report-10x10"
    dictionary = "DICT_4X4_50"      # an OpenCV predefined dictionary (cv2.aruco.DICT_*)

    [room]                           # optional: the room box, for checks and the simulator
    size_x_m = 10.0
    size_y_m = 10.0
    height_m = 6.0

    [[markers]]
    id = 0
    center_m = [3.0, 0.0, 3.6]       # centre of the black square, world frame, metres
    normal = [0.0, 1.0, 0.0]         # out of the wall, into the room (any length)
    size_m = 0.6                     # side of the black square (border included), metres
    up = [0.0, 0.0, 1.0]             # optional: the marker's top edge direction (default +z)

Every problem is a :class:`~robotd.errors.ConfigError` naming the file, the marker and the
key, the bad value and what to do.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robotd.config.loader import parse_toml
from robotd.errors import ConfigError
from robotd.markers.geometry import FloatArray

FORMAT_VERSION = 1
MAX_MARKER_SIZE_M = 5.0  # larger is a unit mistake (cm or mm typed as m)
ROOM_TOLERANCE_M = 0.05  # a surveyed centre may sit this far outside the nominal room box
MIN_UP_NORMAL_ANGLE_DEG = 10.0  # `up` closer than this to the normal has no usable in-plane part
DEFAULT_MAP_RESOURCE = "report_room.toml"

_TOP_KEYS = {"format", "name", "dictionary", "room", "markers"}
_ROOM_KEYS = {"size_x_m", "size_y_m", "height_m"}
_MARKER_KEYS = {"id", "center_m", "normal", "size_m", "up"}


@dataclass(frozen=True)
class Room:
    """The room box [0, size_x] x [0, size_y] x [0, height], metres."""

    size_x_m: float
    size_y_m: float
    height_m: float


@dataclass(frozen=True, eq=False)
class Marker:
    """One surveyed marker. Vectors are unit length, world frame; ``right = up x normal``."""

    id: int
    center: FloatArray
    normal: FloatArray
    up: FloatArray
    size_m: float

    def __post_init__(self) -> None:
        right = np.cross(self.up, self.normal)
        h = self.size_m / 2.0
        r, u, c = right * h, self.up * h, self.center
        corners = np.array([c - r + u, c + r + u, c + r - u, c - r - u])
        corners.flags.writeable = False
        object.__setattr__(self, "_right", right)
        object.__setattr__(self, "_corners", corners)

    @property
    def right(self) -> FloatArray:
        """The marker's left-to-right edge direction as seen from in front of it."""
        return np.asarray(self._right)  # type: ignore[attr-defined]

    def corners(self) -> FloatArray:
        """World corners (4, 3) in ArUco order: top-left, top-right, bottom-right, bottom-left."""
        return np.asarray(self._corners)  # type: ignore[attr-defined]


@dataclass(frozen=True, eq=False)
class MarkerMap:
    """A validated marker map. ``source`` names the file it came from (for messages)."""

    name: str
    dictionary: str
    markers: tuple[Marker, ...]
    room: Room | None
    source: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_id", {m.id: m for m in self.markers})

    @property
    def ids(self) -> tuple[int, ...]:
        """Marker ids in file order."""
        return tuple(m.id for m in self.markers)

    def get(self, marker_id: int) -> Marker | None:
        """The marker with this id, or None if the map has none."""
        by_id: dict[int, Marker] = self._by_id  # type: ignore[attr-defined]
        return by_id.get(marker_id)

    def __len__(self) -> int:
        return len(self.markers)


def _unknown_keys(where: str, table: Mapping[str, Any], allowed: set[str]) -> None:
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, sorted(allowed), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; allowed: {sorted(allowed)}"
            raise ConfigError(f"{where}: unknown key {key!r}{hint}")


def _finite_number(value: Any) -> bool:
    """A finite int or float (not a bool); an int too large for a float is not finite."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # a TOML integer of hundreds of digits
        return False


def _vector(where: str, value: Any) -> FloatArray:
    if not (isinstance(value, list) and len(value) == 3 and all(map(_finite_number, value))):
        raise ConfigError(f"{where} = {value!r:.200}: expected three finite numbers [x, y, z]")
    return np.array([float(v) for v in value])


def _direction(where: str, vec: FloatArray, raw: Any) -> FloatArray:
    """``vec`` scaled to unit length; scaled by its largest component first, so that neither
    huge components (1e308: the norm overflows) nor tiny ones (the norm underflows) break it."""
    scale = float(np.max(np.abs(vec)))
    if scale == 0.0:
        raise ConfigError(f"{where} = {raw!r}: must not be zero")
    unit = vec / scale
    return np.asarray(unit / np.linalg.norm(unit))


def _number(where: str, value: Any, lo: float, hi: float) -> float:
    if not _finite_number(value):
        raise ConfigError(f"{where} = {value!r:.200}: expected a finite number")
    if not lo < value <= hi:
        raise ConfigError(f"{where} = {value!r:.200}: must be > {lo} and <= {hi} (metres)")
    return float(value)


def dictionary_size(dictionary: str) -> int:
    """Number of markers in an OpenCV predefined dictionary (ConfigError if unknown)."""
    import cv2

    code = getattr(cv2.aruco, dictionary, None) if dictionary.startswith("DICT_") else None
    if not isinstance(code, int):
        known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
        raise ConfigError(
            f"dictionary = {dictionary!r}: not an OpenCV dictionary; use one of {known}"
        )
    return int(cv2.aruco.getPredefinedDictionary(code).bytesList.shape[0])


def _marker(where: str, table: Any, n_codes: int, dictionary: str) -> Marker:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a [[markers]] table, got {table!r}")
    _unknown_keys(where, table, _MARKER_KEYS)
    for key in ("id", "center_m", "normal", "size_m"):
        if key not in table:
            raise ConfigError(f"{where}: missing key {key!r}")
    mid = table["id"]
    if isinstance(mid, bool) or not isinstance(mid, int) or not 0 <= mid < n_codes:
        raise ConfigError(
            f"{where}.id = {mid!r}: must be an integer 0..{n_codes - 1} ({dictionary} has {n_codes} codes)"
        )
    where = f"{where} (id {mid})"
    center = _vector(f"{where}.center_m", table["center_m"])
    normal = _direction(
        f"{where}.normal", _vector(f"{where}.normal", table["normal"]), table["normal"]
    )
    raw_up = table.get("up", [0.0, 0.0, 1.0])
    up = _direction(f"{where}.up", _vector(f"{where}.up", raw_up), raw_up)
    angle = math.degrees(math.acos(min(1.0, abs(float(up @ normal)))))
    if angle < MIN_UP_NORMAL_ANGLE_DEG:
        raise ConfigError(
            f"{where}: up {up.round(3).tolist()} is {angle:.1f} deg from the normal "
            f"{normal.round(3).tolist()}; for a marker on a floor or ceiling give `up` "
            "along the marker's top edge"
        )
    up = up - (up @ normal) * normal  # keep only the in-plane part: the edge is in the wall
    up /= np.linalg.norm(up)
    size = _number(f"{where}.size_m", table["size_m"], 0.0, MAX_MARKER_SIZE_M)
    return Marker(id=mid, center=center, normal=normal, up=up, size_m=size)


def parse_marker_map(data: Mapping[str, Any], source: str = "<map>") -> MarkerMap:
    """Validate a decoded TOML document into a :class:`MarkerMap`. Raises ConfigError."""
    where = f"marker map {source}"
    _unknown_keys(where, data, _TOP_KEYS)
    if data.get("format") != FORMAT_VERSION:
        raise ConfigError(f"{where}: format = {data.get('format')!r}; this robotd reads format = 1")
    dictionary = data.get("dictionary", "")
    if not isinstance(dictionary, str):
        raise ConfigError(
            f"{where}: dictionary = {dictionary!r}: expected a name like 'DICT_4X4_50'"
        )
    n_codes = dictionary_size(dictionary)
    room = None
    if "room" in data:
        table = data["room"]
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: [room] must be a table")
        _unknown_keys(f"{where} [room]", table, _ROOM_KEYS)
        missing = _ROOM_KEYS - set(table)
        if missing:
            raise ConfigError(f"{where} [room]: missing {sorted(missing)}")
        room = Room(
            *(
                _number(f"{where} [room].{k}", table[k], 0.0, 1000.0)
                for k in ("size_x_m", "size_y_m", "height_m")
            )
        )
    tables = data.get("markers")
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"{where}: no [[markers]] entries; list every marker you installed")
    markers: list[Marker] = []
    seen: dict[int, int] = {}
    for i, table in enumerate(tables):
        m = _marker(f"{where} markers[{i}]", table, n_codes, dictionary)
        if m.id in seen:
            raise ConfigError(
                f"{where} markers[{i}]: id {m.id} is already used by markers[{seen[m.id]}]; "
                "every marker needs its own code (print a different id)"
            )
        seen[m.id] = i
        if room is not None:
            lo = -ROOM_TOLERANCE_M
            hi = np.array([room.size_x_m, room.size_y_m, room.height_m]) + ROOM_TOLERANCE_M
            if np.any(m.center < lo) or np.any(m.center > hi):
                raise ConfigError(
                    f"{where} markers[{i}] (id {m.id}): center_m {m.center.tolist()} is outside "
                    f"the room box 0..{hi.round(2).tolist()} m; check the survey or [room]"
                )
        markers.append(m)
    name = data.get("name", Path(source).stem)
    return MarkerMap(str(name), dictionary, tuple(markers), room, source)


def default_map_path() -> Path:
    """The shipped map of the report's 10x10 m room (8 markers)."""
    return Path(__file__).resolve().parent / "data" / DEFAULT_MAP_RESOURCE


def marker_map_from_toml(data: bytes | str, source: str = "<map>") -> MarkerMap:
    """Parse and validate a marker map's TOML text (UTF-8 bytes or str). Raises ConfigError."""
    return parse_marker_map(parse_toml(data, source, what="marker map"), source)


def load_marker_map(path: str | Path | None = None) -> MarkerMap:
    """Read and validate a marker map; ``None`` or "" gives the report's room.

    Raises ConfigError if the file is missing, not TOML, or fails validation.
    """
    p = default_map_path() if not path else Path(path)
    try:
        data = p.read_bytes()
    except OSError as err:
        raise ConfigError(
            f"marker map {p}: cannot read it ({err.strerror}); check markers.map_file"
        ) from err
    return marker_map_from_toml(data, str(p))
