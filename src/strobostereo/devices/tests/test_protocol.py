"""The controller's line protocol and the firmware emulator's handling of bad lines."""

from __future__ import annotations

import os
import select

import pytest

from strobostereo.devices import serial_protocol as sp
from strobostereo.devices.emulator import FirmwareEmulator
from strobostereo.devices.spindle import VirtualSpindle


def test_checksum_roundtrip_and_known_value():
    assert sp.encode("ID") == b"$ID*0D\n"  # 'I' ^ 'D' = 0x49 ^ 0x44
    for body in ["ADD 3 4095", "EVT FIRE 12 3 0 455 123456", "OK STAT state=IDLE"]:
        assert sp.decode(sp.encode(body)) == body


@pytest.mark.parametrize("line", [b"$ID*0E\n", b"ID*0D\n", b"$ID\n", b"$ADD 1 2*ZZ\n"])
def test_bad_lines_are_refused(line):
    with pytest.raises(sp.ChecksumError):
        sp.decode(line)


def test_body_may_not_contain_framing():
    with pytest.raises(ValueError):
        sp.encode("A*B")


def _ask(fd, raw: bytes) -> str:
    os.write(fd, raw)
    buf = b""
    while not buf.endswith(b"\n"):
        r, _, _ = select.select([fd], [], [], 2.0)
        assert r, "emulator did not answer"
        buf += os.read(fd, 1024)
    return sp.decode(buf)


def test_emulator_answers_bad_checksum_and_unknown_command():
    with FirmwareEmulator(VirtualSpindle(60, 4096)) as emu:
        fd = os.open(emu.port, os.O_RDWR | os.O_NOCTTY)
        try:
            assert _ask(fd, b"$ID*00\n").startswith("ERR E01")
            assert _ask(fd, sp.encode("HELLO")).startswith("ERR E02")
            assert _ask(fd, sp.encode("ADD x 1")).startswith("ERR E03")
            assert _ask(fd, sp.encode("CPR 8192")).startswith("ERR E03")  # the encoder decodes 4096
            assert _ask(fd, sp.encode("ID")) == "OK ID strobostereo-fw 1 CPR=4096 MAX=4096"
            # the firmware checks the table itself too (the host's checks are not the only line)
            assert _ask(fd, sp.encode("PULSE 0")).startswith("ERR E03")
            assert _ask(fd, sp.encode("ADD 0 100")) == "OK ADD 0"
            assert "increase" in _ask(fd, sp.encode("ADD 0 50"))
            assert _ask(fd, sp.encode("ADD 0 4096")).startswith("ERR E03")
            assert _ask(fd, sp.encode("ADD 0 200 150")).startswith("ERR E03")  # camera lead before the last flash
            assert _ask(fd, sp.encode("ADD 1 0 100")) == "OK ADD 1"
        finally:
            os.close(fd)
