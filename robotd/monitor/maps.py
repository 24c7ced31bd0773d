"""What the map page draws: a field preset or the report's marker room, as plain JSON.

Everything is in frame F (robotd.field), metres; the page draws x_f to the right
and y_f up, to scale. The browser only draws what this module describes, so the field's
markings come from :mod:`robotd.field` (one source of truth with the renderer and the CNN).
"""

from __future__ import annotations

import math
from typing import Any, Final

from robotd.field import FIELD_PRESETS, Grid, field_preset

# The angle-of-arrival report, sections 1.1 and 4.5: its test room is 10 m x 10 m.
ROOM_SIZE_M: Final = 10.0
ROOM_PRESET: Final = "room"
MAP_PRESETS: Final = (*sorted(FIELD_PRESETS), ROOM_PRESET)


def _r(v: float) -> float:
    # Millimetre precision is plenty for drawing and keeps the hello message small.
    return round(float(v), 4)


def field_map(preset: str) -> dict[str, Any]:
    """The field ``preset`` (robotd.field) with its markings and the 108-cell grid.

    Raises ValueError naming the presets for an unknown name.
    """
    geo = field_preset(preset)
    grid = Grid()
    x0, y0, x1, y1 = geo.carpet
    return {
        "kind": "field",
        "name": geo.name,
        "notes": geo.notes,
        "bounds": [_r(min(x0, 0.0)), _r(min(y0, 0.0)), _r(x1), _r(y1)],
        "carpet": [_r(v) for v in geo.carpet],
        "playing_area": [_r(v) for v in geo.playing_area],
        "line_width_m": _r(geo.line_width_m),
        "segments": [[_r(s.x0), _r(s.y0), _r(s.x1), _r(s.y1)] for s in geo.segments],
        "arcs": [[_r(a.cx), _r(a.cy), _r(a.radius), _r(a.start), _r(a.end)] for a in geo.arcs],
        "points": [[_r(x), _r(y)] for x, y in geo.penalty_marks],
        "goal_posts": [[_r(x), _r(y)] for x, y in geo.goal_posts],
        "goal_width_m": _r(geo.goal_width_m),
        "goal_depth_m": _r(geo.goal_depth_m),
        "grid": {"cols": grid.cols, "rows": grid.rows, "cell_m": grid.cell_m},
        "markers": [],
    }


def room_map(
    markers: list[dict[str, Any]] | None = None,
    *,
    size_x_m: float = ROOM_SIZE_M,
    size_y_m: float = ROOM_SIZE_M,
) -> dict[str, Any]:
    """The marker room (the report's is 10 m x 10 m), walls and markers, frame F = room frame.

    ``markers`` are ``{"id", "x", "y", "z"}`` dicts (m), optionally with ``"normal"``
    (``[nx, ny]``, into the room) and ``"size_m"``. A marker outside the room is kept (a
    survey can be wrong) and drawn where it is, so the mistake shows. Raises ValueError
    for a marker without a finite x and y, or a room size that is not positive.
    """
    if not (size_x_m > 0 and size_y_m > 0):
        raise ValueError(f"room size must be positive, got {size_x_m} x {size_y_m} m")
    out = []
    for m in markers or []:
        try:
            x, y = float(m["x"]), float(m["y"])
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"marker {m!r} needs numeric 'x' and 'y' (m)") from err
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"marker {m!r} has a non-finite position")
        entry: dict[str, Any] = {"id": m.get("id"), "x": _r(x), "y": _r(y)}
        entry["z"] = _r(float(m.get("z", 0.0)))
        if m.get("normal") is not None:
            entry["normal"] = [_r(float(v)) for v in m["normal"][:2]]
        if m.get("size_m") is not None:
            entry["size_m"] = _r(float(m["size_m"]))
        out.append(entry)
    sx, sy = float(size_x_m), float(size_y_m)
    return {
        "kind": "room",
        "name": ROOM_PRESET,
        "notes": f"marker room, {sx:g} x {sy:g} m (the angle-of-arrival report's is 10 x 10 m)",
        "bounds": [0.0, 0.0, sx, sy],
        "carpet": [0.0, 0.0, sx, sy],
        "playing_area": [0.0, 0.0, sx, sy],
        "line_width_m": 0.1,
        "segments": [
            [0.0, 0.0, sx, 0.0],
            [sx, 0.0, sx, sy],
            [sx, sy, 0.0, sy],
            [0.0, sy, 0.0, 0.0],
        ],
        "arcs": [],
        "points": [],
        "goal_posts": [],
        "goal_width_m": 0.0,
        "goal_depth_m": 0.0,
        "grid": None,
        "markers": out,
    }


def marker_room_map(map_file: str = "") -> dict[str, Any]:
    """The room and markers of a marker-map file (robotd.markers.map; "" = the report's room).

    Raises ConfigError (from the loader) naming the file and the problem.
    """
    from robotd.markers.map import load_marker_map  # only the room view needs it

    mm = load_marker_map(map_file or None)
    markers = [
        {
            "id": m.id,
            "x": float(m.center[0]),
            "y": float(m.center[1]),
            "z": float(m.center[2]),
            "normal": [float(m.normal[0]), float(m.normal[1])],
            "size_m": m.size_m,
        }
        for m in mm.markers
    ]
    if mm.room is None:
        return room_map(markers)
    return room_map(markers, size_x_m=mm.room.size_x_m, size_y_m=mm.room.size_y_m)


def map_for(preset: str, markers: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """``room_map(markers)`` for ``"room"``, else ``field_map(preset)``.

    ValueError for an unknown name.
    """
    if preset == ROOM_PRESET:
        return room_map(markers)
    if preset not in FIELD_PRESETS:
        raise ValueError(f"unknown map {preset!r}; choose one of {list(MAP_PRESETS)}")
    return field_map(preset)
