"""Rewrite the build machine's paths baked into the ROS 2 wheels' CMake export files.

The ros-jazzy-* wheels were built in a manylinux image whose interpreter lived under
/opt/python/cp311-cp311; their generated CMake export files still name that
interpreter's include directory and numpy's include directory, which makes CMake's
generate step fail ("includes non-existent path") when we build our own interfaces.
Rewrite both strings to this interpreter's paths. Idempotent: run after every install.
"""
from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

import numpy

BUILD_PYTHON = "/opt/python/cp311-cp311"
REPLACEMENTS = {
    f"{BUILD_PYTHON}/include/python3.11": sysconfig.get_paths()["include"],
    f"{BUILD_PYTHON}/lib/python3.11/site-packages/numpy/_core/include": numpy.get_include(),
}


def fix_tree(share: Path) -> int:
    """Rewrite the known build paths in every CMake file under `share`; return files changed."""
    changed = 0
    for path in share.rglob("*.cmake"):
        text = path.read_text(encoding="utf-8", errors="surrogateescape")
        new = text
        for old, repl in REPLACEMENTS.items():
            new = new.replace(old, repl)
        if new != text:
            path.write_text(new, encoding="utf-8", errors="surrogateescape")
            changed += 1
    return changed


def main() -> int:
    prefix = Path(sys.argv[1] if len(sys.argv) > 1 else sys.prefix)
    share = prefix / "share"
    if not share.is_dir():
        print(f"fix_wheel_cmake_paths: {share} does not exist", file=sys.stderr)
        return 1
    for repl in REPLACEMENTS.values():
        if not Path(repl).is_dir():
            print(f"fix_wheel_cmake_paths: replacement path {repl} does not exist", file=sys.stderr)
            return 1
    n = fix_tree(share)
    print(f"fix_wheel_cmake_paths: {n} CMake file(s) rewritten under {share}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
