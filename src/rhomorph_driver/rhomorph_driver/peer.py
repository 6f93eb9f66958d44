"""Which gateway a link may talk to, and the check of a HELLO against it (pure, no rclpy).

Issue 14.2: a fleet opened another fake hardware's pty (a shared ports file; once a reused
/dev/pts/N of another session) and commanded its modules. A port path proves nothing, so the
link proves the peer from its HELLO before it writes a single command (docs/protocol.md §5):
the gateway's id (its EEPROM name; the fake hardware announces the fleet file's), the session
token (0 on real gateways; the launch's random token on fake hardware), and the modules it
serves. A HELLO without the identity block (older firmware) is refused unless the fleet file
says `legacy_hello: true` for that gateway.
"""
from __future__ import annotations

import secrets
from dataclasses import dataclass

from . import protocol as p

SESSION_MAX = 0xFFFFFFFF


def new_session() -> int:
    """A random session token (1..2³²-1) for one launch: its fake hardware and its drivers."""
    return secrets.randbelow(SESSION_MAX) + 1


@dataclass(frozen=True)
class PeerExpectation:
    """The gateway a link was given: its HELLO must show this id, this session and these modules."""

    gateway_id: str
    session: int = p.SESSION_NONE
    modules: tuple[int, ...] = ()
    legacy_hello: bool = False

    def describe(self) -> str:
        """For log lines: 'gateway id 'gw0', session 0x1234abcd'."""
        return f"gateway id {self.gateway_id!r}, session {self.session:#010x}"


def refusal(hello: p.Hello, expect: PeerExpectation) -> str:
    """Why `hello` is not from the expected gateway ('' if it is)."""
    if hello.gateway_id is None:
        if not expect.legacy_hello:
            return (f"its HELLO has no identity block (older firmware?): expected {expect.describe()}; "
                    "refused (set legacy_hello: true for this gateway in the fleet file to accept it)")
    elif hello.gateway_id != expect.gateway_id or hello.session != expect.session:
        return (f"it is gateway id {hello.gateway_id!r}, session {hello.session:#010x}, "
                f"not the expected {expect.describe()}")
    missing = sorted(set(expect.modules) - set(hello.modules))
    if missing:
        return f"it does not serve modules {missing} (its HELLO lists {list(hello.modules)})"
    return ""
