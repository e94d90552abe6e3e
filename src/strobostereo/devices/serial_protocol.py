"""The controller's line protocol: ASCII lines framed as ``$BODY*HH\\n`` (NMEA 0183 style).

``HH`` is the XOR of the bytes of BODY, two upper-case hex digits. BODY is a verb and
space-separated arguments. The full command set is in docs/devices.md; it is shared by the
firmware (firmware/teensy41_strobe), its Python emulator and the pyserial client.
"""

from __future__ import annotations

PROTOCOL_VERSION = 1


class ChecksumError(ValueError):
    pass


def checksum(body: str) -> str:
    x = 0
    for b in body.encode("ascii"):
        x ^= b
    return f"{x:02X}"


def encode(body: str) -> bytes:
    """Frame one line: ``$BODY*HH\\n``."""
    if any(c in body for c in "$*\r\n"):
        raise ValueError(f"body may not contain $ * CR LF: {body!r}")
    return f"${body}*{checksum(body)}\n".encode("ascii")


def decode(line: bytes | str) -> str:
    """Return BODY of one framed line, or raise :class:`ChecksumError`."""
    s = line.decode("ascii", "replace") if isinstance(line, bytes) else line
    s = s.strip()
    if not s.startswith("$") or len(s) < 4 or s[-3] != "*":
        raise ChecksumError(f"not a framed line: {s!r}")
    body, hh = s[1:-3], s[-2:]
    if checksum(body) != hh.upper():
        raise ChecksumError(f"bad checksum in {s!r} (want {checksum(body)})")
    return body
