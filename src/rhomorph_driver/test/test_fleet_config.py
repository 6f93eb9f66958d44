"""Fleet file: gateways / calibration sections."""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from rhomorph_driver.control import Calibration
from rhomorph_driver.errors import FleetConfigError
from rhomorph_driver.fleet_config import load_driver_config, parse_driver_config, read_ports_file, write_ports_file

DATA = Path(__file__).parent / "data"


def _base() -> dict:
    return {"modules": [{"id": 1}, {"id": 2}],
            "gateways": [{"name": "gw0", "port": "/dev/ttyUSB*", "baud": 1000000, "modules": [1, 2]}]}


def test_file_parses_with_calibration() -> None:
    cfg = load_driver_config(DATA / "three_modules.yaml")
    assert [g.name for g in cfg.gateways] == ["gw0"]
    assert cfg.gateway_of(3).modules == (1, 2, 3)
    assert cfg.calibration_of(2) == Calibration(1000, -1)
    assert cfg.calibration_of(1) == Calibration()


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d["gateways"][0].update(baud=115201), "baud"),
    (lambda d: d["gateways"][0].update(modules=[1, 2, 7]), "unknown module 7"),
    (lambda d: d["gateways"][0].update(modules=[1]), r"modules \[2\] are not served"),
    (lambda d: d["gateways"].append({"name": "gw1", "port": "x", "modules": [2]}), "module 2 is on gateways"),
    (lambda d: d.update(calibration={1: {"direction": 0}}), "direction"),
    (lambda d: d.update(calibration={1: {"zero": 3}}), "unknown keys"),
    (lambda d: d.update(calibration={9: {}}), "unknown module 9"),
    (lambda d: d.pop("gateways"), "gateways"),
    (lambda d: d["modules"][1].update(id=0), r"<dict>: modules\[1\]\.id: 0 is not a module id 1\.\.65534"),
    (lambda d: d["modules"][0].update(id=65535), r"modules\[0\]\.id: 65535 is not a module id"),
    (lambda d: d["modules"][0].update(id=True), r"modules\[0\]\.id: True is not an integer"),
])
def test_bad_sections_are_refused_with_the_reason(mutate: Callable[[dict[str, Any]], object], match: str) -> None:
    d = _base()
    mutate(d)
    with pytest.raises(FleetConfigError, match=match):
        parse_driver_config(d)


def test_ports_file_round_trip(tmp_path: Path) -> None:
    f = tmp_path / "ports.json"
    assert read_ports_file(f) == {}
    write_ports_file(f, {"gw0": "/dev/pts/9"})
    assert read_ports_file(f) == {"gw0": "/dev/pts/9"}
    f.write_text("{half")
    assert read_ports_file(f) == {}
