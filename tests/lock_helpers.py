"""A real process that holds a folder (``mvitac.runtime.lock.hold``) until it is killed."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
from pathlib import Path

HOLDER = """
import sys, time
from pathlib import Path
from mvitac.runtime.lock import hold
part = None if sys.argv[3] == "-" else int(sys.argv[3])
with hold(Path(sys.argv[1]), sys.argv[2], part=part):
    print("held", flush=True)
    time.sleep(120)
"""


@contextlib.contextmanager
def holding_process(folder: Path, what: str, part: int | None = None, kill: bool = False):
    """A subprocess holding ``folder`` for ``what``; yields it once it holds the lock. Ends it
    with SIGKILL (``kill``: its record stays behind, as a killed writer's) or SIGTERM."""
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder), what,
                             "-" if part is None else str(part)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line == "held\n", (line, proc.stderr.read() if proc.poll() is not None else "")
        yield proc
    finally:
        proc.send_signal(signal.SIGKILL if kill else signal.SIGTERM)
        proc.wait(30)
