"""``shrinkfold print``: run an SL1 job on the bench.

Sequence: connect (``M110 N-1``), the start G-code, then per layer the motion cycle (lift, peel,
lower), ``M400``, and only after its ``ok`` the projector shows the mask for the exposure time and
blanks; then the end G-code. Every step is logged (:mod:`.joblog`); ``--resume LOG`` skips the
finished layers and exposes an interrupted one again in full. On Ctrl-C the projector is blanked
first, then the motion stopped (``M410``). Progress (layer i/n, time left) goes to stderr.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shrinkfold.masks.printer.joblog import JobLog, read_log
from shrinkfold.masks.printer.marlin import MarlinLink
from shrinkfold.masks.printer.projector import Projector, open_projector
from shrinkfold.masks.sl1 import Sl1Job, read_sl1

from shrinkfold.errors import ShrinkfoldError


@dataclass(frozen=True)
class PrintOptions:
    """The ``shrinkfold print`` arguments (CONTRACT command line)."""

    job: Path
    port: str
    baud: int | None = None
    log: Path | None = None
    resume: Path | None = None
    projector: str = "window"
    timeout_s: float = 30.0
    quiet: bool = False


def default_log(job: Path) -> Path:
    """``<job>.log.jsonl`` beside the job (``top.sl1`` -> ``top.log.jsonl``)."""
    return job.with_suffix(".log.jsonl")


def open_port(device: str, baud: int, timeout_s: float) -> Any:
    """Open a serial port exclusively.

    Raises:
        ShrinkfoldError: no such device, busy, or not a serial port.
    """
    import serial

    if not Path(device).exists() and "://" not in device:
        raise ShrinkfoldError(f"--port {device}: no such device")
    try:
        port = serial.Serial(device, baud, timeout=0.2, write_timeout=timeout_s, exclusive=True)
    except ValueError as exc:  # pyserial's check of the settings, e.g. a baud rate
        raise ShrinkfoldError(f"--port {device}: {' '.join(str(exc).split())}") from None
    except serial.SerialException as exc:
        message = " ".join(str(exc).split())
        if "lock" in message.lower() or "busy" in message.lower():
            raise ShrinkfoldError(f"--port {device}: busy (another program has it open)") from None
        raise ShrinkfoldError(f"--port {device}: cannot open ({message})") from None
    return port


class _Progress:
    def __init__(self, total: int, quiet: bool) -> None:
        self.total = total
        self.quiet = quiet
        self.started = time.monotonic()
        self.done = 0

    def layer(self, i: int, exposure: float, left_layers: int) -> None:
        if self.quiet:
            return
        elapsed = time.monotonic() - self.started
        per = elapsed / self.done if self.done else exposure
        left = per * left_layers
        print(
            f"layer {i + 1}/{self.total}: exposing {exposure:g} s, about {left:.0f} s left",
            file=sys.stderr,
            flush=True,
        )


def _program(job: Sl1Job) -> dict[str, Any]:
    if job.settings is None:
        raise ShrinkfoldError(
            f"{job.path}: no shrinkfold.json in the job (a foreign SL1): its motion cycle is "
            f"unknown; build the job with shrinkfold"
        )
    gcode: dict[str, Any] = job.settings["gcode"]
    if len(gcode["layers"]) != job.layers:
        raise ShrinkfoldError(f"{job.path}: shrinkfold.json has G-code for the wrong layer count")
    return gcode


def check_link_options(options: PrintOptions) -> None:
    """Refuse a baud rate or timeout no link can use, before anything is opened.

    Raises:
        ShrinkfoldError: naming the option and its value.
    """
    if options.baud is not None and options.baud <= 0:
        raise ShrinkfoldError(
            f"--baud {options.baud}: must be a positive number of bits per second "
            f"(Marlin boards use 115200 or 250000)"
        )
    if not math.isfinite(options.timeout_s) or options.timeout_s <= 0:
        raise ShrinkfoldError(
            f"--timeout {options.timeout_s:g}: must be a finite number of seconds > 0"
        )


def print_job(options: PrintOptions) -> None:
    """Print (or resume) a job; see the module docstring.

    Raises:
        ShrinkfoldError: a bad job, port, log or projector, or a failure of the printer; the log
            then tells ``--resume`` where to continue.
        KeyboardInterrupt: after blanking and stopping the motion.
    """
    check_link_options(options)
    job = read_sl1(options.job)
    program = _program(job)
    layers = range(job.layers)
    todo = list(layers)
    reexpose: list[tuple[int, str]] = []  # (layer, why)
    carried: list[int] = []  # layers the resumed log had finished
    if options.resume is not None:
        state = read_log(options.resume)
        if state.sha256 != job.sha256:
            raise ShrinkfoldError(
                f"--resume {options.resume}: the log is of another job (sha256 "
                f"{state.sha256[:12]}..., {options.job} is {job.sha256[:12]}...)"
            )
        todo = [i for i in layers if i not in state.finished]
        carried = sorted(state.finished)
        reexpose = [(i, state.reexpose_reason(i)) for i in sorted(state.interrupted)]
        if not todo:
            if not options.quiet:
                print(f"{options.job}: every layer is finished already", file=sys.stderr)
            return
    log_path = options.log or options.resume or default_log(options.job)
    settings = job.settings or {}
    baud = options.baud or int(settings.get("printer", {}).get("baud", 115200))
    port = open_port(options.port, baud, options.timeout_s)
    projector: Projector | None = None
    log = JobLog(log_path)
    current: int | None = None
    link = MarlinLink(port, options.port, timeout_s=options.timeout_s)
    try:
        projector = open_projector(options.projector, job.pixels)
        log.event(
            "job", job=str(options.job), sha256=job.sha256, layers=job.layers, port=options.port
        )
        if options.resume is not None:
            # the finished layers go into the new log too: resumed into another --log, a
            # later --resume of that log must not expose them again
            log.event("resume", from_layer=todo[0], layers_left=len(todo), finished=carried)
            for i, why in reexpose:
                log.event("reexpose", layer=i, reason=why)
        link.connect()
        for line in program["start"]:
            link.send(line)
        progress = _Progress(len(todo), options.quiet)
        for k, i in enumerate(todo):
            current = i
            log.event("layer_start", layer=i)
            for line in program["layers"][i]:
                link.send(line)
            link.send("M400")  # answered only when the motion has stopped: the exposure gate
            exposure = job.exposure(i)
            progress.layer(k, exposure, len(todo) - k)
            log.event("exposure_begin", layer=i)  # before the light: a crash in show() counts
            on = projector.show(i, job.slices[i])
            log.event("exposure_on", layer=i, on=on)
            projector.wait(exposure - (time.monotonic() - on))
            off = projector.blank()
            log.event("exposure_end", layer=i, on=on, off=off, seconds=off - on)
            progress.done += 1
            current = None
        for line in program["end"]:
            link.send(line)
        log.event("done", resends=link.resends)
        if not options.quiet:
            count = f"{len(todo)} layer{'' if len(todo) == 1 else 's'}"
            print(f"{options.job}: {count} printed", file=sys.stderr)
    except KeyboardInterrupt:
        if projector is not None:
            projector.blank(aborted=True)
        link.quickstop()
        log.event("interrupted", layer=current)
        raise
    except ShrinkfoldError as exc:
        if projector is not None:
            projector.blank(aborted=True)
        log.event("error", layer=current, message=str(exc))
        if not link.job_started:
            raise
        raise ShrinkfoldError(
            f"{exc}; layer {current if current is not None else '-'} of {options.job}; "
            f"continue with --resume {log_path}"
        ) from None
    finally:
        if projector is not None:
            projector.close()
        log.close()
        with contextlib.suppress(Exception):  # closing a vanished device: nothing left to do
            port.close()
