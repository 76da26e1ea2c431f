"""A Marlin-like board on a pseudo-terminal pair, with deterministic fault injection.

The board reads lines from the master end of an ``os.openpty()`` pair (both ends raw) and answers
like Marlin: numbered lines with checksums, ``M110`` line-number resets, ``Resend:`` after a bad
checksum or an out-of-order line, ``ok`` per accepted line, ``echo:busy: processing`` every 2 s
while it waits, ``M400`` answered only when the simulated motion has stopped, unnumbered ``M105``
answered ``ok T:...``, ``M410`` quick stop. It keeps the slave end open itself, so hosts may come
and go (a resumed print reconnects to the same board).

Faults (``--faults``): a comma list of ``KIND@LINE[:ARG]``; each fires once, when the numbered
line LINE first arrives (LINE -1 is the host's ``M110 N-1`` handshake):

=================  ==========================================================================
``corrupt``        one byte of the line is flipped on the wire (checksum mismatch -> resend)
``resend_old:K``   instead of running the line, ask for line LINE-K again (default 2)
``resend_unsent:K`` run the line, then ask for line LINE+K, never sent (default 5)
``storm:K``        reject the next K arrivals of the line with resend requests (default 5)
``drop_ok``        run the line, lose its ``ok``
``busy:S``         say ``echo:busy: processing`` every second for S seconds first (default 5)
``wait``           say ``wait`` first
``garbage``        send a line of garbage and noise bytes before the answer
``nul``            send NUL bytes before and inside the answer
``reset``          reset the board: ``start``, line numbers and motion state lost
``halt``           ``Error:Printer halted. kill() called!``, then answer nothing
``stall:S``        stop reading for S seconds (default 4)
``mute``           answer nothing from then on
``babble``         answer every line with noise only from then on (a wrong baud rate mid-job)
``unplug``         close the port and exit
=================  ==========================================================================

``--trace FILE`` writes JSONL events with ``time.monotonic()`` times: ``exec`` (every command
run, with its line number), ``ok`` (every numbered line's ``ok``), ``quickstop``, ``fault``.
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import sys
import time
import tty
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import IO, Any, Final

from shrinkfold.masks.printer.marlin import checksum

from shrinkfold.errors import ShrinkfoldError

FAULT_DEFAULTS: Final[dict[str, float | None]] = {
    "corrupt": None,
    "resend_old": 2,
    "resend_unsent": 5,
    "storm": 5,
    "drop_ok": None,
    "busy": 5.0,
    "wait": None,
    "garbage": None,
    "nul": None,
    "reset": None,
    "halt": None,
    "stall": 4.0,
    "mute": None,
    "babble": None,
    "unplug": None,
}
#: A line of noise, as a wrong baud rate or a bad cable gives.
NOISE_LINE: Final = b"\x9c#!@garbage%\x7f\xff line noise\r\n"
#: Marlin's host keep-alive interval while busy, s.
KEEPALIVE_S: Final = 2.0
_FAULT = re.compile(r"([a-z_]+)@(-?\d+)(?::([0-9.]+))?")


@dataclass(frozen=True)
class Fault:
    kind: str
    line: int
    arg: float | None


def parse_faults(spec: str) -> list[Fault]:
    """``KIND@LINE[:ARG],...`` -> faults.

    Raises:
        ShrinkfoldError: an unknown kind or a malformed item.
    """
    out = []
    for item in filter(None, (s.strip() for s in spec.split(","))):
        m = _FAULT.fullmatch(item)
        if not m or m.group(1) not in FAULT_DEFAULTS:
            raise ShrinkfoldError(
                f"--faults {item!r}: expected KIND@LINE[:ARG] with KIND one of "
                f"{', '.join(FAULT_DEFAULTS)}"
            )
        kind = m.group(1)
        arg = float(m.group(3)) if m.group(3) else FAULT_DEFAULTS[kind]
        out.append(Fault(kind, int(m.group(2)), arg))
    return out


class Board:
    """The simulated Marlin board on a master pty file descriptor.

    Args:
        fd: the master end.
        faults: the faults to inject.
        trace: an open text file for JSONL events, or None.
        speed: motion runs this many times faster than real time.
    """

    def __init__(self, fd: int, faults: list[Fault], trace: IO[str] | None, speed: float) -> None:
        self.fd = fd
        self.faults = {f.line: f for f in faults}
        self.trace = trace
        self.speed = max(speed, 1e-6)
        self.last_n = -1
        self.z = 0.0
        self.motion_until = time.monotonic()
        self.storm: dict[int, int] = {}
        self.muted = False
        self.babbling = False
        self.buffer = b""

    # -- output --------------------------------------------------------------------------------

    def emit(self, text: str | bytes) -> None:
        if self.muted:
            return
        data = text if isinstance(text, bytes) else (text + "\n").encode("ascii")
        os.write(self.fd, data)

    def log(self, event: str, **fields: Any) -> None:
        if self.trace is not None:
            self.trace.write(json.dumps({"event": event, "t": time.monotonic(), **fields}) + "\n")
            self.trace.flush()

    def ok(self, n: int | None) -> None:
        # logged before it is sent: the host may act on it before this process runs again
        if n is not None:
            self.log("ok", n=n)
        self.emit("ok")

    def resend(self, error: str) -> None:
        self.emit(f"Error:{error}, Last Line: {self.last_n}")
        self.emit(f"Resend: {self.last_n + 1}")
        self.emit("ok")

    # -- motion --------------------------------------------------------------------------------

    def wait_motion(self, until: float) -> None:
        """Block until ``until`` (monotonic), saying busy every ``KEEPALIVE_S``."""
        last = time.monotonic()
        while (now := time.monotonic()) < until:
            time.sleep(min(until - now, 0.05))
            if time.monotonic() - last >= KEEPALIVE_S:
                self.emit("echo:busy: processing")
                last = time.monotonic()

    def queue(self, seconds: float) -> None:
        start = max(time.monotonic(), self.motion_until)
        self.motion_until = start + seconds / self.speed

    def execute(self, cmd: str, n: int | None) -> bool:
        """Run one command; False when it sent its own answer (none further)."""
        self.log("exec", n=n, cmd=cmd)
        words = cmd.split()
        code = words[0].upper() if words else ""
        params: dict[str, float] = {}
        for w in words[1:]:
            try:
                params[w[0].upper()] = float(w[1:])
            except ValueError:
                continue
        if code in ("G0", "G1"):
            if "Z" in params:
                feed = params.get("F", 300.0)
                self.queue(abs(params["Z"] - self.z) / max(feed, 1e-6) * 60.0)
                self.z = params["Z"]
        elif code == "G4":
            self.queue(params.get("P", 0.0) / 1000.0 + params.get("S", 0.0))
        elif code == "G28":
            self.queue(1.0)
            self.z = 0.0
        elif code == "M400":
            self.wait_motion(self.motion_until)
        elif code == "M105":
            self.emit("ok T:21.0 /0.0 B:21.0 /0.0 @:0 B@:0")
            return False
        elif code in ("G21", "G90", "G91", "M84", "M110", "M82", "M83"):
            pass
        else:
            self.emit(f'echo:Unknown command: "{cmd}"')
        return True

    # -- lines ---------------------------------------------------------------------------------

    def handle(self, raw: bytes) -> None:
        """One received line, Marlin's way, with the faults of its line number."""
        text = raw.decode("ascii", "replace").strip()
        if not text:
            return
        m = re.match(r"N(-?\d+)\s", text)
        n = int(m.group(1)) if m else None
        fault = self.faults.pop(n, None) if n is not None else None
        if fault is not None:
            self.log("fault", kind=fault.kind, n=n, arg=fault.arg)
            injected = self.inject(fault, text)
            if injected is None:
                return
            text = injected
        if self.muted:
            return
        if self.babbling:
            self.emit(NOISE_LINE)
            return
        if n is not None and n in self.storm and self.storm[n] > 0:
            self.storm[n] -= 1
            self.resend("checksum mismatch")
            return
        if n is None:
            cmd = text.split("*")[0].strip()
            if cmd.upper().startswith("M410"):
                self.motion_until = time.monotonic()
                self.log("quickstop")
                return
            if self.execute(cmd, None):
                self.ok(None)
            return
        body, star, cs = text.partition("*")
        if not star:
            self.resend("No Checksum with line number")
            return
        try:
            good = int(cs.strip()) == checksum(body)
        except ValueError:
            good = False
        if not good:
            self.resend("checksum mismatch")
            return
        cmd = body.split(None, 1)[1] if " " in body else ""
        if cmd.upper().startswith("M110"):
            pm = re.search(r"N(-?\d+)", cmd[4:])
            self.last_n = int(pm.group(1)) if pm else n
            self.log("exec", n=n, cmd=cmd)
            self.ok(n)
            return
        if n != self.last_n + 1:
            self.resend("Line Number is not Last Line Number+1")
            return
        self.last_n = n
        answer = self.execute(cmd, n)
        if fault is not None and fault.kind == "drop_ok":
            return
        if fault is not None and fault.kind == "resend_unsent":
            self.emit(f"Resend: {n + int(fault.arg or 5)}")
            self.emit("ok")
            return
        if fault is not None and fault.kind in ("garbage", "nul"):
            noise = b"\xfe\x81\x13" if fault.kind == "garbage" else b"\x00\x00\x00"
            self.log("ok", n=n)
            self.emit(noise + b"ok\n")
            return
        if answer:
            self.ok(n)

    def inject(self, fault: Fault, text: str) -> str | None:
        """Apply a fault to an arriving line; None when the line is consumed by it."""
        kind, arg = fault.kind, fault.arg
        if kind == "corrupt":
            i = text.index(" ") + 1 if " " in text else 0
            flipped = chr(ord(text[i]) ^ 0x01)
            return text[:i] + flipped + text[i + 1 :]
        if kind == "resend_old":
            assert arg is not None
            self.emit(f"Resend: {max(0, self.last_n + 1 - int(arg))}")
            self.emit("ok")
            return None
        if kind == "storm":
            self.storm[fault.line] = int(arg or 5)
            return text
        if kind == "busy":
            end = time.monotonic() + float(arg or 5.0)
            while time.monotonic() < end:
                self.emit("echo:busy: processing")
                time.sleep(min(1.0, max(0.0, end - time.monotonic())))
            return text
        if kind == "wait":
            self.emit("wait")
            return text
        if kind == "garbage":
            self.emit(NOISE_LINE)
            return text
        if kind == "nul":
            self.emit(b"\x00\x00\x00\x00\x00\x00\n")
            return text
        if kind == "reset":
            self.last_n = -1
            self.motion_until = time.monotonic()
            self.z = 0.0
            self.buffer = b""
            self.emit("start")
            self.emit("echo: External Reset")
            return None
        if kind == "halt":
            self.emit("Error:Printer halted. kill() called!")
            self.muted = True
            return None
        if kind == "stall":
            time.sleep(float(arg or 4.0))
            return text
        if kind == "mute":
            self.muted = True
            return None
        if kind == "babble":
            self.babbling = True
            self.emit(NOISE_LINE)
            return None
        if kind == "unplug":
            raise _Unplug
        return text

    def run(self) -> None:
        """Serve until unplugged or terminated."""
        while True:
            ready, _, _ = select.select([self.fd], [], [], 0.5)
            if not ready:
                continue
            try:
                chunk = os.read(self.fd, 4096)
            except OSError:
                time.sleep(0.05)  # no host has the slave open: wait for one
                continue
            self.buffer += chunk
            while b"\n" in self.buffer:
                line, self.buffer = self.buffer.split(b"\n", 1)
                self.handle(line)


class _Unplug(Exception):
    pass


def serve(
    faults: list[Fault], trace: Path | None = None, speed: float = 1.0, quiet: bool = False
) -> None:
    """Open the pty pair, print the device path (first stdout line), run the board."""
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    device = os.ttyname(slave)
    print(device, flush=True)
    if not quiet:
        print(f"virtual printer on {device} ({len(faults)} faults)", file=sys.stderr, flush=True)

    def stop(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, stop)
    fh = open(trace, "a", encoding="utf-8") if trace is not None else None  # noqa: SIM115
    board = Board(master, faults, fh, speed)
    try:
        board.run()
    except _Unplug:
        board.log("unplug")
    finally:
        os.close(master)
        os.close(slave)
        if fh is not None:
            fh.close()
