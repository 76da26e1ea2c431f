"""The host side of the Marlin serial protocol (FACTS: Printrun, OctoPrint).

Every command goes out as ``N<n> <cmd>*<checksum>`` (checksum: XOR of the bytes before ``*``),
one line in flight: the next line is sent only after the board's ``ok``. The board may answer

- ``ok``: the line was accepted (``ok`` means accepted, not finished: ``M400`` answers only after
  the motion has stopped, which is what gates an exposure);
- ``Resend: N`` / ``rs N`` followed by ``ok``: lines before N arrived; send again from N. N at or
  below the line in flight replays from the history; N just after it confirms the line in flight
  (a board that had executed a line whose ``ok`` was lost says so); N beyond anything sent is a
  confused counter, realigned with ``M110``;
- ``echo:busy: processing``: still working, keep waiting; ``wait``: idle, nothing to do;
- ``start``: the board was reset. Before the job that is the boot banner; during it the motion
  state is lost and the job fails;
- ``Error:...``: line errors (checksum, line number) precede a resend and are recovered; any other
  error (``Error:Printer halted``) ends the job.

Silence is met with unnumbered ``M105`` probes (their ``ok T:...`` proves the board alive; the line
in flight is then sent again under the same number, which the board's line-number check keeps from
running twice). After ``timeout_s`` of complete silence the link gives up; lines no board sends
(noise, a wrong baud rate) count as silence.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from typing import Any, Final

from shrinkfold.errors import ShrinkfoldError

#: Consecutive resend requests within one command before the link gives up.
MAX_RESENDS: Final = 25
#: Error lines that belong to a resend request (recovered, not fatal).
_RECOVERABLE = re.compile(r"checksum|line ?number|no checksum|format error|last line", re.I)
_RESEND = re.compile(r"^(?:resend|rs)\s*:?\s*N?:?\s*(-?\d+)", re.I)
_PRINTABLE = re.compile(r"[^\x20-\x7e]")
#: Lines a Marlin board sends; only these prove it alive. Others (noise, a wrong baud rate's
#: bytes) are skipped and do not hold off the silence timeout.
_MARLIN_LINE = re.compile(
    r"^(?:ok|rs\b|resend|echo|wait|busy|error|start|t:|b:|x:|//|marlin|firmware_name|cap:)", re.I
)


def checksum(text: str) -> int:
    """Marlin's checksum: XOR of the ASCII bytes of ``text``."""
    value = 0
    for b in text.encode("ascii"):
        value ^= b
    return value


def frame(n: int, command: str) -> str:
    """``N<n> <command>*<checksum>`` (no line end)."""
    body = f"N{n} {command}"
    return f"{body}*{checksum(body)}"


class MarlinLink:
    """One line in flight over a pyserial port.

    Args:
        port: an open ``serial.Serial`` (``read``, ``write``, ``in_waiting``).
        device: the device name, for messages.
        timeout_s: complete silence (probes unanswered) after which the link gives up, s.
        probe_s: silence after which an ``M105`` probe is sent, s.
        on_line: called with every cleaned line received (logging, tests).
    """

    def __init__(
        self,
        port: Any,
        device: str,
        timeout_s: float = 30.0,
        probe_s: float | None = None,
        on_line: Callable[[str], None] | None = None,
    ) -> None:
        self.port = port
        self.device = device
        self.timeout_s = timeout_s
        self.probe_s = probe_s if probe_s is not None else min(3.0, timeout_s / 3)
        self.on_line = on_line
        self.next_n = 0
        self.history: dict[int, str] = {}
        self.job_started = False
        self.resends = 0
        self._buffer = b""

    # -- bytes ---------------------------------------------------------------------------------

    def _write(self, text: str) -> None:
        import serial

        try:
            self.port.write((text + "\n").encode("ascii"))
        except serial.SerialTimeoutException:
            raise ShrinkfoldError(
                f"printer on {self.device}: write stalled for {self.timeout_s:g} s (the board "
                f"stopped reading)"
            ) from None
        except (serial.SerialException, OSError) as exc:
            raise ShrinkfoldError(f"printer on {self.device}: disconnected ({exc})") from None

    def _readline(self, wait_s: float) -> str | None:
        """The next cleaned, non-empty line, or None after ``wait_s`` without one."""
        import serial

        deadline = time.monotonic() + wait_s
        while True:
            while b"\n" in self._buffer:
                raw, self._buffer = self._buffer.split(b"\n", 1)
                line = _PRINTABLE.sub("", raw.decode("ascii", "replace").replace("\ufffd", ""))
                line = line.strip()
                if line:
                    if self.on_line is not None:
                        self.on_line(line)
                    return line
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                self.port.timeout = min(left, 0.2)
                chunk = self.port.read(max(1, self.port.in_waiting))
            except (serial.SerialException, OSError) as exc:
                raise ShrinkfoldError(
                    f"printer on {self.device}: disconnected ({' '.join(str(exc).split())})"
                ) from None
            self._buffer += chunk

    # -- protocol ------------------------------------------------------------------------------

    def _fatal_line(self, line: str, what: str) -> None:
        """Raise for ``start`` during the job and for non-line errors."""
        if line == "start" or line.startswith("start "):
            if self.job_started:
                raise ShrinkfoldError(
                    f"printer on {self.device} was reset during the job (it sent 'start' while "
                    f"{what}): the cover position is lost"
                )
        elif line.lower().startswith("error") and not _RECOVERABLE.search(line):
            raise ShrinkfoldError(f"printer on {self.device} reports {line!r} while {what}")

    def connect(self) -> None:
        """Reset the line numbers (``M110 N-1``) until the board acknowledges.

        Raises:
            ShrinkfoldError: no answer within ``timeout_s``.
        """
        started = time.monotonic()
        with_error = False
        while time.monotonic() - started < self.timeout_s:
            self._write(frame(-1, "M110 N-1"))
            sent = time.monotonic()
            while time.monotonic() - sent < self.probe_s:
                line = self._readline(self.probe_s - (time.monotonic() - sent))
                if line is None:
                    break
                self._fatal_line(line, "connecting")
                low = line.lower()
                if _RESEND.match(line) or low.startswith("error"):
                    with_error = True
                elif low.startswith("ok"):
                    if with_error:
                        with_error = False
                        break  # the reset line was garbled: send it again
                    self.next_n = 0
                    self.history.clear()
                    return
        raise ShrinkfoldError(
            f"printer on {self.device} never answered: no 'ok' to M110 in {self.timeout_s:g} s "
            f"(is it powered, is --baud right?)"
        )

    def send(self, command: str) -> None:
        """Send one numbered command and return when the board has accepted it.

        Raises:
            ShrinkfoldError: reset, halt, error, disconnect, resend storm or silence.
        """
        self.job_started = True
        n = self.next_n
        self.next_n += 1
        self.history[n] = frame(n, command)
        self.history.pop(n - 64, None)
        inflight = n
        self._write(self.history[n])
        written = last_rx = last_probe = time.monotonic()
        pending: int | None = None  # a resend request waiting for its "ok"
        realigning = False
        resends = 0
        noise, noise_at, noise_last = 0, 0.0, ""  # lines no board sends, since the last one
        what = f"sending line {n} ({command})"
        while True:
            line = self._readline(0.25)
            now = time.monotonic()
            if line is not None and not _MARLIN_LINE.match(line):
                noise, noise_at, noise_last = noise + 1, now, line
                line = None
            if line is None:
                if now - last_rx > self.timeout_s:
                    if noise and now - noise_at < self.timeout_s / 2:  # still babbling
                        raise ShrinkfoldError(
                            f"printer on {self.device} sent only unreadable lines for "
                            f"{self.timeout_s:g} s ({noise}, the last {noise_last[:40]!r}) "
                            f"while {what}: is --baud right, is the cable sound?"
                        )
                    raise ShrinkfoldError(
                        f"printer on {self.device} stopped answering: no reply in "
                        f"{self.timeout_s:g} s (M105 probes unanswered) while {what}"
                    )
                if now - max(last_rx, last_probe) > self.probe_s:
                    self._write("M105")
                    last_probe = now
                continue
            last_rx = now
            noise = 0
            self._fatal_line(line, what)
            low = line.lower()
            match = _RESEND.match(line)
            if match:
                pending = int(match.group(1))
                resends += 1
                self.resends += 1
                if resends > MAX_RESENDS:
                    raise ShrinkfoldError(
                        f"printer on {self.device}: resend storm, {resends} resend requests "
                        f"while {what} (last for line {pending}): check the cable and baud rate"
                    )
                continue
            if not low.startswith("ok"):
                continue  # busy, wait, echo, garbage: keep waiting
            probe_reply = "t:" in low
            if probe_reply and pending is None:
                # The board is alive but our line got no answer: send it again, same number.
                if now - written > self.probe_s:
                    self._write(self.history[inflight])
                    written = now
                continue
            if pending is None:
                if realigning or inflight == n:
                    return
                inflight += 1
                self._write(self.history[inflight])
                written = now
                continue
            k, pending = pending, None
            if k == inflight + 1 and inflight == n:
                return  # the board already had the line in flight
            if (k in self.history and k <= n) or k == inflight + 1:
                inflight = k
                self._write(self.history[k])
                written = now
            else:
                # A request for a line never sent: the board's counter is off. It claims every
                # line before k, so it has ours; realign its counter on our last line.
                realigning = True
                inflight = n
                self._write(frame(n, f"M110 N{n}"))
                written = now

    def quickstop(self) -> None:
        """Stop the motion now (unnumbered ``M410``, no answer awaited); errors are ignored."""
        try:
            self.port.write(b"M410\n")
            self.port.flush()
        except Exception:  # the link may be gone already: stopping is best effort
            return
