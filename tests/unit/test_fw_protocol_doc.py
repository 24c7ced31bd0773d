"""PROTOCOL.md states the same layouts as messages.py (the spec and the code cannot drift)."""

from __future__ import annotations

import re
from pathlib import Path

import firmware_iface
from firmware_iface import messages as m

DOC = (Path(firmware_iface.__file__).parent / "PROTOCOL.md").read_text()
TYPE_NAMES = {"B": "u8", "b": "i8", "H": "u16", "h": "i16", "I": "u32", "i": "i32", "f": "f32"}
SIZES = {"B": 1, "b": 1, "H": 2, "h": 2, "I": 4, "i": 4, "f": 4}


def _section(type_id: int) -> str:
    name = m.MsgType(type_id).name
    match = re.search(
        rf"^### 0x{type_id:02X} {name} — body (\d+) B\n(.*?)(?=^###|^## |\Z)", DOC, re.M | re.S
    )
    assert match, f"PROTOCOL.md has no section for 0x{type_id:02X} {name}"
    assert int(match.group(1)) == m.MESSAGE_TYPES[type_id].STRUCT.size
    return match.group(2)


def test_every_message_section_matches_its_layout():
    for type_id, cls in m.MESSAGE_TYPES.items():
        rows = re.findall(r"^\| (\d+) \| (\w+) \| (\w+(?:\[\d\])?) \|", _section(type_id), re.M)
        want, off = [], 0
        for name, code, count in cls.LAYOUT:
            want.append((str(off), name, TYPE_NAMES[code] + (f"[{count}]" if count > 1 else "")))
            off += SIZES[code] * count
        assert rows == want, f"{cls.__name__}: doc {rows} != code {want}"


def test_summary_table_sizes_and_directions():
    for type_id, cls in m.MESSAGE_TYPES.items():
        name = m.MsgType(type_id).name
        row = re.search(rf"^\| 0x{type_id:02X} \| {name} \| (.+?) \| (\d+) \| (\d+) \|", DOC, re.M)
        assert row, name
        direction, body, wire = row.groups()
        assert direction == ("host → MCU" if type_id < 0x80 else "MCU → host")
        assert int(body) == cls.STRUCT.size
        assert int(wire) == m.HEADER.size + cls.STRUCT.size + m.CRC.size + 2  # COBS + 0x00
