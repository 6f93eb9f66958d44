"""The AVR builds of both firmwares (avr-gcc, ATmega328P @ 16 MHz) with the size check:
the build prints RAM and flash use and fails above 85 % of 2 KB RAM or 95 % of 30 KB flash."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

from ros_testing import WORKSPACE

FIRMWARE = WORKSPACE / "firmware"
SIZE = re.compile(r"SIZE (\w+): RAM (\d+) / 2048 bytes .*flash (\d+) / 30720 bytes")


def _toolchain() -> None:
    r = subprocess.run([str(WORKSPACE / "scripts" / "setup_firmware.sh")], capture_output=True, text=True)
    assert r.returncode == 0, f"the AVR toolchain is missing (scripts/setup_firmware.sh): {r.stderr}"


def test_avr_builds_of_gateway_and_module_fit(tmp_path: Path) -> None:
    _toolchain()
    r = subprocess.run(["make", "-C", str(FIRMWARE), "avr", f"BUILD={tmp_path}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    sizes = {m.group(1): (int(m.group(2)), int(m.group(3))) for m in SIZE.finditer(r.stdout)}
    print("\n".join(line for line in r.stdout.splitlines() if line.startswith("SIZE")))
    assert set(sizes) == {"gateway", "module"}
    for name, (ram, flash) in sizes.items():
        assert 0 < ram <= 0.85 * 2048, name
        assert 1000 < flash <= 0.95 * 30720, name
    for name in sizes:
        hexfile = tmp_path / "avr" / f"{name}.hex"
        lines = hexfile.read_text().split()
        assert lines[-1] == ":00000001FF" and all(x.startswith(":") for x in lines)
        # the ELF is really an AVR image with the ISR table at 0
        head = subprocess.run(["avr-objdump", "-h", str(tmp_path / "avr" / f"{name}.elf")],
                              capture_output=True, text=True).stdout
        assert "elf32-avr" in head and ".text" in head


def test_the_size_check_fails_above_its_limit(tmp_path: Path) -> None:
    _toolchain()
    r = subprocess.run(["make", "-C", str(FIRMWARE), "avr", f"BUILD={tmp_path}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    elf = tmp_path / "avr" / "gateway.elf"
    ok = subprocess.run([str(FIRMWARE / "size_check.sh"), "avr-size", str(elf), "2048", "30720", "85", "95"],
                        capture_output=True, text=True)
    assert ok.returncode == 0
    tight = subprocess.run([str(FIRMWARE / "size_check.sh"), "avr-size", str(elf), "512", "30720", "85", "95"],
                           capture_output=True, text=True)
    assert tight.returncode == 1 and "over the limit" in tight.stderr
    # and through make: a RAM limit below what the gateway uses fails the build
    r = subprocess.run(["make", "-C", str(FIRMWARE), "-B", f"BUILD={tmp_path}", "RAM_MAX_PCT=10",
                        f"{tmp_path}/avr/gateway.hex"], capture_output=True, text=True)
    assert r.returncode != 0 and "over the limit" in r.stderr
    assert not elf.exists()
