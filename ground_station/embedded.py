"""Start a private ``fwsim`` process: ``gcs --embedded`` and the test fixtures.

:func:`start_fwsim` picks a free loopback port, a temporary state dir (unless
one is given), starts ``python -m firmware_sim`` listening on that port only
(no default discovery, so it never meets other processes), waits for its
``ready`` line and yields a :class:`FwsimHandle`. Leaving the context
terminates the process (SIGTERM, then SIGKILL after 5 s) and removes the
temporary state dir.
"""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ground_station.errors import LinkError

__all__ = ["FwsimHandle", "free_port", "start_fwsim", "spawn_fwsim"]

_READY_TIMEOUT = 60.0  # s: first start may compile the engine (numba cache then loads fast)
#: s: once a realtime fwsim said it is loading its engine (a cold cache compiles it)
_LOADING_TIMEOUT = 900.0


def free_port() -> int:
    """A TCP port on 127.0.0.1 free right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class FwsimHandle:
    """A running fwsim: where to ``--connect``, its sysid, state dir and process."""

    endpoint: str
    sysid: int
    state_dir: Path
    process: subprocess.Popen
    args: list[str] = field(default_factory=list)
    ready_line: str = ""
    log_path: Path | None = None

    def alive(self) -> bool:
        return self.process.poll() is None

    def kill(self, sig: int = signal.SIGKILL) -> None:
        """Send a signal (SIGKILL by default: the crash the atomic store must survive)."""
        if self.alive():
            self.process.send_signal(sig)
            self.process.wait(timeout=10)

    def stop(self) -> int | None:
        """SIGTERM, then SIGKILL if it does not exit within 5 s; returns the exit code."""
        if self.alive():
            self.process.terminate()
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=5)
        if self.process.stdout is not None:
            self.process.stdout.close()
        return self.process.returncode

    def log(self) -> str:
        """The fwsim's diagnostics (stderr) so far."""
        return self.log_path.read_text(errors="replace") if self.log_path else ""


def spawn_fwsim(
    *,
    sysid: int = 1,
    state_dir: str | Path,
    clock: str = "lockstep",
    extra_args: Sequence[str] = (),
    signing_key_file: str | None = None,
    port: int | None = None,
    zenoh: bool = True,
    default_discovery: bool = False,
    env: dict | None = None,
    ready_timeout: float = _READY_TIMEOUT,
    connect: str | None = None,
    prefix: Sequence[str] = (),
) -> FwsimHandle:
    """Start fwsim and wait for its ready line (no cleanup: see :func:`start_fwsim`).

    Diagnostics (stderr) go to ``state_dir/fwsim.log`` (:meth:`FwsimHandle.log`).
    ``zenoh=False`` passes ``--no-zenoh`` (give ``--mavlink`` in ``extra_args``);
    ``default_discovery=True`` gives no zenoh endpoint at all (the loopback hub
    discovery, ``$FWSIM_ZENOH_HUB``), and ``endpoint`` is then the hub's.
    ``ready_timeout`` bounds the wait for the ready line (longer once a realtime
    fwsim says it is loading its engine). ``connect`` makes it ``--connect`` there
    instead of listening (a client of that router). ``prefix`` runs it under another
    program (``ip netns exec NS``: a firmware on another "host").
    """
    from shared.transport import hub_endpoint

    args = [sys.executable, "-m", "firmware_sim", "--sysid", str(sysid),
            "--state-dir", str(state_dir), "--clock", clock]
    if not zenoh:
        endpoint = ""
        args.append("--no-zenoh")
    elif default_discovery:
        endpoint = (env or {}).get("FWSIM_ZENOH_HUB") or hub_endpoint()
    elif connect is not None:
        endpoint = connect
        args += ["--connect", connect]
    else:
        endpoint = f"tcp/127.0.0.1:{port or free_port()}"
        args += ["--listen", endpoint]
    if signing_key_file:
        args += ["--signing-key-file", str(signing_key_file)]
    args += list(extra_args)
    # diagnostics go to a file, not a pipe: a pipe nobody reads would, once full,
    # block the firmware in the middle of a run
    log_path = Path(state_dir) / "fwsim.log"
    Path(state_dir).mkdir(parents=True, exist_ok=True)
    with open(log_path, "ab") as log:
        proc = subprocess.Popen(
            [*prefix, *args], stdout=subprocess.PIPE, stderr=log, text=True,
            env={**os.environ, **(env or {})},
        )
    line = _ready_line(proc, log_path, ready_timeout)
    return FwsimHandle(endpoint, sysid, Path(state_dir), proc, args, line, log_path)


def _ready_line(proc: subprocess.Popen, log_path: Path, timeout: float) -> str:
    """Wait for fwsim's ``fwsim N ready`` line on its stdout (raw reads: a buffered
    readline after select() could pull that line into a buffer select() never sees).

    A realtime fwsim first says ``fwsim N loading`` and then loads (with a cold numba
    cache: compiles) its engine before it is ready; from that line on the wait is
    :data:`_LOADING_TIMEOUT`, not ``timeout``.
    """
    fd = proc.stdout.fileno()
    deadline = time.monotonic() + timeout
    pending = b""
    said = ""  # its last line that was not the ready line (e.g. why it waits)
    while time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.1)
        if ready:
            chunk = os.read(fd, 65536)
            pending += chunk
            *lines, pending = pending.split(b"\n")
            for raw in lines:
                text = raw.decode(errors="replace").strip()
                if " ready:" in text:
                    return text
                if " loading:" in text:
                    deadline = max(deadline, time.monotonic() + _LOADING_TIMEOUT)
                said = text or said
            if chunk:
                continue
        if proc.poll() is not None:
            err = log_path.read_text(errors="replace")[-2000:]
            raise LinkError(f"fwsim exited with {proc.returncode} before ready: {err.strip()}")
    proc.kill()
    raise LinkError(f"fwsim not ready within {timeout:g} s" + (f": {said}" if said else ""))


@contextlib.contextmanager
def start_fwsim(
    *,
    sysid: int = 1,
    state_dir: str | Path | None = None,
    clock: str = "lockstep",
    extra_args: Sequence[str] = (),
    signing_key_file: str | None = None,
) -> Iterator[FwsimHandle]:
    """Context manager: a private fwsim for the duration of the block.

    Leaving the block asks the fwsim to stop and returns at once: a (non-daemon)
    thread waits for the process to exit (0.4 s: zenoh's close, the interpreter's)
    and removes the temporary state dir, while the caller goes on (writes its
    report, prints); the interpreter waits for that thread before it exits.
    """
    tmp = None
    if state_dir is None:
        tmp = tempfile.mkdtemp(prefix=f"fwsim{sysid}-")
        state_dir = tmp
    handle = spawn_fwsim(sysid=sysid, state_dir=state_dir, clock=clock,
                         extra_args=extra_args, signing_key_file=signing_key_file)
    def stop() -> None:
        handle.stop()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)

    try:
        yield handle
    finally:
        handle.process.terminate()  # asked now; waited for beside the caller's next steps
        threading.Thread(target=stop, name=f"fwsim{sysid}-stop").start()
