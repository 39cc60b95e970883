"""Generate companion/wire/layouts.py: the MAVLink message table (ids, CRC extras, wire layouts).

Reads pymavlink's ardupilotmega v2.0 dialect once, so that the runtime never imports it (~0.1 s).
Run: .venv/bin/python tools/gen_layouts.py   (then commit the regenerated layouts.py)
"""

from __future__ import annotations

import inspect
import struct
import sys
from pathlib import Path

# MAVLink C type -> (numpy little-endian scalar dtype, struct format char); mavgen's type table.
C_TYPES: dict[str, tuple[str, str]] = {
    "float": ("<f4", "f"),
    "double": ("<f8", "d"),
    "char": ("S1", "c"),
    "int8_t": ("i1", "b"),
    "uint8_t": ("u1", "B"),
    "uint8_t_mavlink_version": ("u1", "B"),
    "int16_t": ("<i2", "h"),
    "uint16_t": ("<u2", "H"),
    "int32_t": ("<i4", "i"),
    "uint32_t": ("<u4", "I"),
    "int64_t": ("<i8", "q"),
    "uint64_t": ("<u8", "Q"),
}

OUT_PATH = Path(__file__).resolve().parent.parent / "companion" / "wire" / "layouts.py"


def extension_fields(cls: type) -> set[str]:
    """Names of MAVLink 2 extension fields: mavgen_python gives exactly those a default in __init__."""
    params = inspect.signature(cls.__init__).parameters.values()
    return {p.name for p in params if p.default is not inspect.Parameter.empty}


def message_entry(cls: type) -> tuple:
    """(id, name, crc_extra, base_len, full_len, fields) for one pymavlink message class.

    fields: tuple of (name, numpy dtype string, count) in wire order; count is the array length
    (1 for a scalar); char[N] becomes one 'S{N}' item, as pymavlink returns it as one bytes value.
    """
    type_of = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    ext = extension_fields(cls)
    fields = []
    fmt = "<"
    base_len = 0
    full_len = 0
    seen_ext = False
    for name, alen in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
        np_type, fchar = C_TYPES[type_of[name]]
        count = max(alen, 1)
        if type_of[name] == "char":
            fields.append((name, f"S{count}", 1))
            fmt += f"{count}s" if alen else "c"
        else:
            fields.append((name, np_type, count))
            fmt += f"{alen}{fchar}" if alen else fchar
        size = struct.calcsize("<" + (f"{count}s" if type_of[name] == "char" else count * fchar))
        full_len += size
        if name in ext:
            seen_ext = True
        else:
            if seen_ext:
                raise SystemExit(f"{cls.msgname}: base field {name} after an extension field")
            base_len += size
    # The struct format pymavlink itself unpacks with must be the one our field list implies.
    if fmt != cls.unpacker.format or full_len != cls.unpacker.size:
        raise SystemExit(f"{cls.msgname}: derived format {fmt} != pymavlink {cls.unpacker.format}")
    return (cls.id, cls.msgname, cls.crc_extra, base_len, full_len, tuple(fields))


def render(entries: list[tuple], version: str) -> str:
    """layouts.py source: the table as one text block (compiles in ~1 ms, unlike 18k literal
    nodes: tuples cost ~40 ms per interpreter start when bytecode is not cached)."""
    lines = [
        '"""MAVLink message table generated from pymavlink\'s ardupilotmega dialect: DO NOT EDIT.',
        "",
        "Regenerate with `python tools/gen_layouts.py`. MESSAGES entries: (msg_id, name, crc_extra,",
        "base_len, full_len, fields); fields in wire order as (name, numpy dtype, count); base_len is",
        "the payload length without MAVLink 2 extension fields, full_len with them.",
        '"""',
        "",
        f'PYMAVLINK_VERSION = "{version}"',
        'DIALECT = "ardupilotmega"',
        "",
        "# One 'msg id name crc_extra base_len full_len' line per message, then one",
        "# 'field dtype count' line per field in wire order.",
        '_TABLE = """',
    ]
    for msg_id, name, crc_extra, base_len, full_len, fields in entries:
        lines.append(f"msg {msg_id} {name} {crc_extra} {base_len} {full_len}")
        for fname, dt, count in fields:
            lines.append(f"  {fname} {dt} {count}")
    lines += [
        '"""',
        "",
        "",
        "def _parse(text: str) -> tuple:",
        "    messages: list = []",
        "    for line in text.splitlines():",
        "        parts = line.split()",
        "        if not parts:",
        "            continue",
        '        if parts[0] == "msg":',
        "            msg_id, name, crc_extra, base_len, full_len = parts[1:]",
        "            messages.append((int(msg_id), name, int(crc_extra), int(base_len), int(full_len), []))",
        "        else:",
        "            messages[-1][5].append((parts[0], parts[1], int(parts[2])))",
        "    return tuple((*m[:5], tuple(m[5])) for m in messages)",
        "",
        "",
        "MESSAGES = _parse(_TABLE)",
    ]
    return "\n".join(lines) + "\n"


def build_entries() -> list[tuple]:
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    return [message_entry(dialect.mavlink_map[k]) for k in sorted(dialect.mavlink_map)]


def pymavlink_version() -> str:
    from importlib.metadata import version

    return version("pymavlink")


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0]) if args else OUT_PATH
    out.write_text(render(build_entries(), pymavlink_version()))
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
