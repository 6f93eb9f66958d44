#!/usr/bin/env python3
"""Intel HEX EEPROM image of a gateway's or a module's configuration (layout: firmware/README.md).

    tools/eeprom_image.py --channel 76 --ids 1,2,3 --id gw0 -o gw0.eep   # gateway gw0 serving 1, 2, 3
    tools/eeprom_image.py --channel 76 --ids 7 -o module7.eep      # module 7
    avrdude -p atmega328p -c arduino -P /dev/ttyUSB0 -b 115200 -U eeprom:w:gw0.eep:i
"""
from __future__ import annotations

import argparse
import struct
import sys

MAX_IDS = 24
GATEWAY_ID_LEN = 16


def image(channel: int, ids: list[int], gateway_id: str = "") -> bytes:
    """The EEPROM bytes: 'R' 'M' version 1, channel, n, ids as u16 little endian; with a
    gateway id (what its HELLO announces: the fleet file's gateway `id:` or name) version 2,
    the id appended, 16 bytes NUL padded."""
    if not 0 <= channel <= 125:
        raise ValueError(f"RF channel {channel} outside 0..125")
    if not 1 <= len(ids) <= MAX_IDS or len(set(ids)) != len(ids):
        raise ValueError(f"1..{MAX_IDS} distinct module ids needed, got {ids}")
    if any(not 1 <= m <= 65534 for m in ids):
        raise ValueError(f"module ids must lie in 1..65534, got {ids}")
    body = bytes([channel, len(ids)]) + struct.pack(f"<{len(ids)}H", *ids)
    if not gateway_id:
        return b"RM\x01" + body
    if not 1 <= len(gateway_id) <= GATEWAY_ID_LEN or not all(" " <= ch <= "~" for ch in gateway_id):
        raise ValueError(f"gateway id {gateway_id!r}: 1..{GATEWAY_ID_LEN} printable ASCII characters")
    return b"RM\x02" + body + gateway_id.encode("ascii").ljust(GATEWAY_ID_LEN, b"\0")


def intel_hex(data: bytes, base: int = 0) -> str:
    """Data records of 16 bytes and the end record."""
    lines = []
    for off in range(0, len(data), 16):
        chunk = data[off:off + 16]
        addr = base + off
        rec = bytes([len(chunk), addr >> 8, addr & 0xFF, 0]) + chunk
        lines.append(":" + rec.hex().upper() + f"{(-sum(rec)) & 0xFF:02X}")
    lines.append(":00000001FF")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--channel", type=int, default=76)
    ap.add_argument("--ids", required=True, help="comma-separated module ids (one for a module)")
    ap.add_argument("--id", default="", help="gateway only: its id (the fleet file's gateway `id:` or "
                    "name), announced in HELLO; without it the gateway announces 'gw0'")
    ap.add_argument("-o", "--output", required=True)
    args = ap.parse_args(argv)
    try:
        ids = [int(x) for x in args.ids.split(",")]
        text = intel_hex(image(args.channel, ids, args.id))
    except ValueError as err:
        print(f"eeprom_image: {err}", file=sys.stderr)
        return 2
    with open(args.output, "w") as f:
        f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
