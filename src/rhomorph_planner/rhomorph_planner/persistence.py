"""The planner's persisted configuration: a fleet YAML file written atomically (no rclpy).

Write = temp file in the same directory + flush + fsync + os.replace (+ fsync of the
directory), so a crash leaves either the old or the new file, never a torn one. The file
is a fleet file (fleet/modules/connections, θ in degrees) plus a `planner` section with the
kinematic tree parents chosen by AssignNewParent, so a restart rebuilds the same tree.
"""
from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from rhomorph_kinematics import errors as kerr
from rhomorph_kinematics.configuration import Configuration, Connection

from .errors import ConfigurationStoreError


def configuration_document(config: Configuration,
                           parents: Mapping[int, Connection | None] | None = None,
                           extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The YAML document of a configuration (+ tree parents, + extra top-level sections)."""
    doc = config.to_dict()
    if parents:
        doc["planner"] = {"parents": {int(m): c.as_list() for m, c in sorted(parents.items())
                                      if c is not None}}
    for key, value in (extra or {}).items():
        doc.setdefault(key, value)
    return doc


def save_configuration(path: str | Path, config: Configuration,
                       parents: Mapping[int, Connection | None] | None = None,
                       extra: Mapping[str, Any] | None = None) -> None:
    """Atomically replace `path` with the configuration (temp file, fsync, os.replace)."""
    target = Path(path)
    text = yaml.safe_dump(configuration_document(config, parents, extra), sort_keys=False)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        dir_fd = os.open(target.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError as err:
        raise ConfigurationStoreError(f"cannot write the configuration to {target}: {err}") from err


def load_configuration(path: str | Path) -> tuple[Configuration, dict[int, Connection | None]]:
    """Load a fleet/state file: the configuration and the tree parents it records (maybe none)."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as err:
        raise ConfigurationStoreError(f"cannot read configuration file {p}: {err}") from err
    try:
        config = Configuration.from_dict(data, source=str(p))
        parents: dict[int, Connection | None] = {}
        raw = (data.get("planner") or {}).get("parents") or {}
        if not isinstance(raw, Mapping):
            raise ConfigurationStoreError(f"{p}: planner.parents is not a mapping")
        for m, c in raw.items():
            conn = Connection(*[int(v) for v in c])
            if conn in config.connections and int(m) in config.modules:
                parents[int(m)] = conn
    except (kerr.KinematicsError, TypeError, ValueError, AttributeError) as err:
        raise ConfigurationStoreError(f"{p}: not a valid configuration: {err}") from err
    return config, parents
