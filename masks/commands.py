"""The masks and printing subcommands: ``masks``, ``print``, ``virtual-printer``, ``job inspect``.

:func:`register` adds them to the ``shrinkfold`` parser; handlers import their heavy modules when
they run, so ``shrinkfold --help`` stays fast. Handlers return the exit code and raise
:class:`shrinkfold.errors.ShrinkfoldError` for user errors.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def register(subparsers: Any, common: argparse.ArgumentParser) -> None:
    """Add ``masks``, ``print``, ``virtual-printer`` and ``job`` (``inspect``) to ``subparsers``."""
    m = subparsers.add_parser(
        "masks",
        parents=[common],
        help="(re)write the masks, SL1 jobs and cut outline of a build folder",
        description="Slice the resin of OUT's layout, write masks/<side>/*.png, <side>.sl1, "
        "<side>.job.json, outline.svg and outline.dxf into OUT.",
    )
    m.add_argument("out", type=Path, metavar="OUT")
    m.add_argument(
        "--printer",
        metavar="NAME|FILE",
        help="printer profile (default: the build's, else mipsl_1080p)",
    )
    m.set_defaults(run=_cmd_masks)

    p = subparsers.add_parser(
        "print",
        parents=[common],
        help="print an SL1 job over a Marlin serial link",
        description="Print JOB.sl1: motion over the serial port (Marlin protocol), every "
        "exposure gated behind an M400 answered 'ok'.",
    )
    p.add_argument("job", type=Path, metavar="JOB.sl1")
    p.add_argument("--port", required=True, metavar="DEVICE", help="serial device")
    p.add_argument("--baud", type=int, help="baud rate (default: the job's printer profile)")
    p.add_argument("--log", type=Path, metavar="FILE", help="job log (default <job>.log.jsonl)")
    p.add_argument("--resume", type=Path, metavar="LOG", help="continue the job of this log")
    p.add_argument(
        "--projector",
        default="window",
        metavar="window[:DISPLAY]|record:DIR",
        help="full-screen window on a display (default 0), or record frames into DIR",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="give up when the printer stays silent this long, probes included (default 30)",
    )
    p.set_defaults(run=_cmd_print)

    v = subparsers.add_parser(
        "virtual-printer",
        parents=[common],
        help="serve a Marlin-like board on a pseudo-terminal (for tests and dry runs)",
        description="Serve a Marlin-like board on a pseudo-terminal pair; the first stdout line "
        "is its device path. FAULTS: comma list of KIND@LINE[:ARG] (see shrinkfold.masks."
        "printer.virtual).",
    )
    v.add_argument("--faults", default="", metavar="SPEC", help="e.g. corrupt@5,drop_ok@9")
    v.add_argument("--trace", type=Path, metavar="FILE", help="JSONL of executed commands")
    v.add_argument(
        "--speed", type=float, default=1.0, metavar="X", help="run the motion X times faster"
    )
    v.set_defaults(run=_cmd_virtual_printer)

    j = subparsers.add_parser(
        "job", parents=[common], help="print jobs", description="Work with SL1 print jobs."
    )
    jsub = j.add_subparsers(dest="job_command", required=True, metavar="ACTION")
    ji = jsub.add_parser(
        "inspect",
        parents=[common],
        help="layers, area per layer, exposure, field use",
        description="Validate JOB.sl1 and show its layers, area per layer, exposure, field use "
        "and registration holes.",
    )
    ji.add_argument("job", type=Path, metavar="JOB.sl1")
    ji.add_argument("--json", action="store_true", help="one JSON object instead of text")
    ji.set_defaults(run=_cmd_job_inspect)


def _say(quiet: bool) -> Any:
    def say(message: str) -> None:
        if not quiet:
            print(message, file=sys.stderr, flush=True)

    return say


def _cmd_masks(args: argparse.Namespace) -> int:
    from shrinkfold.masks.profile import load_profile
    from shrinkfold.masks.stage import rewrite_masks

    from shrinkfold.checks import check_printer_field
    from shrinkfold.errors import ShrinkfoldError
    from shrinkfold.layout import read_layout
    from shrinkfold.report.html import refresh_record

    out: Path = args.out
    if not (out / "layout.json").is_file():
        raise ShrinkfoldError(f"{out}: no layout.json (is it a build folder?)")
    layout = read_layout(out / "layout.json")
    profile = load_profile(args.printer or _build_printer(out))
    checks = rewrite_masks(out, layout, profile, _say(args.quiet), design=out.name)
    field = check_printer_field(layout, profile.field_mm, profile.name)
    refresh_record(out, [field, *checks])
    for c in checks:
        if not args.quiet:
            print(f"{c.name}: {c.detail}", file=sys.stderr)
    print(out)
    return 0


def _build_printer(out: Path) -> str | None:
    """The printer profile the build of ``out`` used (its jobs' record: the profile file where
    it still exists, a relative one taken from the build's own working folder, else its
    name), or None for the default."""
    try:
        cwd = Path(json.loads((out / "provenance.json").read_text())["cwd"])
    except (OSError, ValueError, KeyError, TypeError):
        cwd = Path.cwd()
    for side in ("top", "bottom"):
        try:
            printer = json.loads((out / f"{side}.job.json").read_text())["printer"]
            name, source = str(printer["name"]), printer.get("source")
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            continue
        if isinstance(source, str) and (cwd / source).is_file():
            return str(cwd / source)
        return name
    return None


def _cmd_job_inspect(args: argparse.Namespace) -> int:
    from shrinkfold.masks.sl1 import describe, describe_text, read_sl1

    info = describe(read_sl1(args.job))
    print(json.dumps(info) if args.json else describe_text(info))
    return 0


def _cmd_print(args: argparse.Namespace) -> int:
    from shrinkfold.masks.printer.run import PrintOptions, print_job

    options = PrintOptions(
        job=args.job,
        port=args.port,
        baud=args.baud,
        log=args.log,
        resume=args.resume,
        projector=args.projector,
        timeout_s=args.timeout,
        quiet=args.quiet,
    )
    print_job(options)
    return 0


def _cmd_virtual_printer(args: argparse.Namespace) -> int:
    from shrinkfold.masks.printer.virtual import parse_faults, serve

    serve(parse_faults(args.faults), trace=args.trace, speed=args.speed, quiet=args.quiet)
    return 0
