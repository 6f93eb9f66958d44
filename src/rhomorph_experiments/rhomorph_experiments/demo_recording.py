"""Record a run from a Python launcher (e.g. `make demo`): start `record`, stop it cleanly, say where.

    from rhomorph_experiments.demo_recording import Recording
    with Recording(Path("artifacts/demo_bag")) as rec:   # blocks until the fleet topics are recorded
        ...                                              # the run
    print(f"bag: {rec.bag}")                             # closed, metadata.yaml written

or, for a hook that wants a handle with `stop()`: `rec = Recording(bag, announce=print).start()`.
"""
from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from pathlib import Path

from rhomorph_bringup.processes import ProcessGroup, find_executable

from .errors import ScenarioError

FLEET_REGEX = r"^/rhomorph/|^/diagnostics$"


class Recording:
    """`record` as a child process for the duration of a `with` block."""

    def __init__(self, bag: Path, regex: str = FLEET_REGEX, wait_topics: tuple[str, ...] = (),
                 timeout_s: float = 30.0, log: Path | None = None, overwrite: bool = False,
                 announce: Callable[[str], None] | None = None) -> None:
        """Record topics matching `regex` into `bag`; wait for `wait_topics` first.

        `overwrite` removes an earlier bag at that path (only a directory holding nothing but
        metadata.yaml and .mcap files); `announce` (e.g. print) is told where the bag is.
        """
        self.bag = Path(bag).resolve()
        self.overwrite = overwrite
        self.announce = announce
        self.regex = regex
        self.wait_topics = wait_topics
        self.timeout_s = timeout_s
        self.log_path = log or self.bag.with_name(self.bag.name + ".record.log")
        self._group: ProcessGroup | None = None

    def _log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def start(self) -> Recording:
        """Start the recorder (same as entering the `with` block); returns self."""
        return self.__enter__()

    def stop(self) -> Path:
        """Stop the recorder and close the bag; returns the bag directory."""
        self.__exit__()
        return self.bag

    def __enter__(self) -> Recording:
        """Start the recorder; ScenarioError if it dies or misses a topic before the deadline."""
        if self.bag.exists() and self.overwrite:
            foreign = [p.name for p in self.bag.iterdir() if p.name != "metadata.yaml" and p.suffix != ".mcap"]
            if foreign:
                raise ScenarioError(f"{self.bag} holds {foreign}: not a bag, not removed")
            shutil.rmtree(self.bag)
        self._group = ProcessGroup(self.log_path.parent)
        name = self.log_path.name.removesuffix(".log")
        if name == self.log_path.name:
            raise ScenarioError(f"the recorder's log {self.log_path} must end in .log")
        self._name = name
        proc = self._group.start(name, [find_executable("rhomorph_experiments", "record"), "--regex", self.regex,
                                        "-o", str(self.bag)])
        deadline = time.monotonic() + self.timeout_s
        # "recording to" is logged once the signal handlers and the writer are in place
        while not (f"recording to {self.bag}" in self._log()
                   and all(f"recording {t} " in self._log() for t in self.wait_topics)):
            if proc.poll() is not None:
                raise ScenarioError(f"record exited with {proc.returncode}: {self._log()[-1000:]}")
            if time.monotonic() > deadline:
                self.__exit__()
                raise ScenarioError(f"record did not subscribe to {self.wait_topics} within {self.timeout_s} s")
            time.sleep(0.05)
        if self.announce:
            self.announce(f"recording to {self.bag}")
        return self

    def __exit__(self, *exc: object) -> None:
        """SIGINT the recorder and wait for the bag to be closed (SIGKILL after the deadline)."""
        group, self._group = self._group, None
        if group is None:
            return
        running = not group.dead()
        code = group.stop(self._name, timeout=self.timeout_s)
        if not running:
            return
        if self.announce:
            closed = [ln for ln in self._log().splitlines() if "bag closed" in ln]
            detail = closed[-1].split("bag closed", 1)[1] if closed else f" (record exited with {code})"
            self.announce(f"bag closed{detail}")
