"""The ``shrinkfold`` command line (CONTRACT). Imports nothing heavy until a command runs.

Exit codes: 0 success, 1 user error (one line ``shrinkfold: error: ...`` on stderr), 2 usage.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn, TextIO

from shrinkfold.errors import ShrinkfoldWarning

if TYPE_CHECKING:
    from shrinkfold.checks import Check

UNITS = ("mm", "cm", "m", "in")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.print_usage(sys.stderr)
        self.exit(2, f"shrinkfold: usage error: {message}\n")


def _common(default: object = False) -> _Parser:
    common = _Parser(add_help=False)
    common.add_argument("--debug", action="store_true", default=default, help="show tracebacks")
    common.add_argument(
        "--quiet",
        action="store_true",
        default=default,
        help="no progress on stderr (warnings and errors are still printed)",
    )
    return common


def _tolerance_option(parser: argparse.ArgumentParser, help: str) -> None:
    """The closed loop's ``--tolerance-mm MM`` (build --optimize, optimize OUT)."""
    parser.add_argument("--tolerance-mm", type=float, metavar="MM", help=help)


def make_parser() -> argparse.ArgumentParser:
    # the commands' own --debug / --quiet leave the top level's value when not given
    # (`shrinkfold --quiet build ...` is quiet too)
    common = _common(argparse.SUPPRESS)
    parser = _Parser(
        prog="shrinkfold",
        description="Design tool for 4D-printed self-folding shrink-film shells: folding codes, "
        "parametric CAD, fold simulation, masks and print jobs.",
        parents=[_common()],
    )
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=_Parser
    )

    b = sub.add_parser(
        "build",
        parents=[common],
        help="build a design script, codes file or surface into a build folder",
        description="Build SOURCE (design script .py, codes .json, or surface) into OUT.",
    )
    b.add_argument("source", type=Path, metavar="SOURCE")
    b.add_argument("-o", "--out", type=Path, help="build folder (default build/<SOURCE stem>)")
    b.add_argument(
        "--set",
        dest="assignments",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a build() parameter of a design script (repeatable)",
    )
    b.add_argument("--patch-size", type=float, metavar="MM", help="patch edge L, mm")
    b.add_argument("--element-mm", type=float, metavar="MM", help="simulation element edge")
    b.add_argument("--calibration", metavar="FILE", help="calibration name or TOML file")
    b.add_argument("--printer", metavar="NAME|FILE", help="printer profile (default mipsl_1080p)")
    b.add_argument("--skip", default="", metavar="STAGES", help="comma list of sim,masks,report")
    b.add_argument(
        "--allow-failed-checks", action="store_true", help="write OUT even if checks fail"
    )
    b.add_argument("--optimize", action="store_true", help="closed-loop pattern optimisation")
    _tolerance_option(
        b, "with --optimize: stop at this max distance to the target (default 2 %% of the "
        "target's diameter; recorded for shrinkfold optimize OUT)",
    )  # fmt: skip
    b.add_argument(
        "--no-clamps",
        dest="clamps",
        action="store_false",
        help="no two-sided clamps (metric control of doubly curved targets; docs/patterns.md)",
    )
    b.add_argument("--units", choices=UNITS, default="mm", help="units of a surface SOURCE")
    b.set_defaults(run=_cmd_build)

    c = sub.add_parser(
        "codes",
        parents=[common],
        help="describe a surface (or design) as folding codes",
        description="Write the folding codes of SURFACE (or of a design script / codes file).",
    )
    c.add_argument("surface", type=Path, metavar="SURFACE")
    c.add_argument("-o", "--out", type=Path, required=True, metavar="CODES.json")
    c.add_argument("--patch-size", type=float, metavar="MM")
    c.add_argument("--calibration", metavar="FILE")
    c.add_argument("--units", choices=UNITS, default="mm")
    c.set_defaults(run=_cmd_codes)

    n = sub.add_parser(
        "new",
        parents=[common],
        help="write a new design script from templates/",
        description="Write NAME.py (or the path NAME) from a design template.",
    )
    n.add_argument("name", metavar="NAME")
    n.add_argument("--template", default="grid", help="template name (templates/designs/*.py)")
    n.set_defaults(run=_cmd_new)

    sim = sub.add_parser(
        "simulate",
        parents=[common],
        help="simulate the fold of a build folder",
        description="Simulate OUT's layout: folded.ply, folded_mid.ply, fold.gif, metrics.json.",
    )
    sim.add_argument("out", type=Path, metavar="OUT")
    sim.add_argument("--element-mm", type=float, metavar="MM", help="hex element edge (0.5)")
    sim.set_defaults(run=_cmd_simulate)

    opt = sub.add_parser(
        "optimize",
        parents=[common],
        help="rebuild a build folder with closed-loop pattern optimisation",
        description="Rebuild OUT from the source and options its provenance.json records, "
        "with --optimize: the whole part is simulated and each patch's pattern adjusted "
        "toward the target surface.",
    )
    opt.add_argument("out", type=Path, metavar="OUT")
    _tolerance_option(
        opt, "stop at this max distance to the target (default: the one OUT's build "
        "recorded, else 2 %% of the target's diameter; build OUT again to drop it)",
    )  # fmt: skip
    opt.set_defaults(run=_cmd_optimize)

    cal = sub.add_parser(
        "calibrate",
        parents=[common],
        help="fit the simulator to coupon measurements",
        description="Fit the fold simulator on the one-axis coupon rows of MEASUREMENTS.csv "
        "(default: the shipped Table 2), predict the dual-axis rows, write CALIBRATION.toml.",
    )
    cal.add_argument("measurements", type=Path, nargs="?", metavar="MEASUREMENTS.csv")
    cal.add_argument("-o", "--out", type=Path, required=True, metavar="CALIBRATION.toml")
    cal.add_argument(
        "--synthesize",
        action="store_true",
        help="also simulate the pattern families into a phi -> pattern lookup (issue 7)",
    )
    cal.add_argument("--element-mm", type=float, default=0.5, metavar="MM")
    cal.add_argument(
        "--poisson",
        type=float,
        metavar="NU",
        help="Poisson's ratio of film and resin, fixed during the fit (default: the shipped "
        "calibration's)",
    )
    cal.add_argument(
        "--max-evals", type=int, default=60, help="fit evaluations (0: keep the [sim] as is)"
    )
    cal.set_defaults(run=_cmd_calibrate)

    from shrinkfold.masks.commands import register as register_masks

    register_masks(sub, common)
    return parser


def _progress(quiet: bool) -> Callable[[str], None]:
    start = time.monotonic()

    def say(message: str) -> None:
        if not quiet:
            print(f"[{time.monotonic() - start:6.1f} s] {message}", file=sys.stderr, flush=True)

    return say


def _cmd_build(args: argparse.Namespace) -> int:
    from shrinkfold.build import BuildOptions, build

    options = BuildOptions(
        out=args.out,
        assignments=args.assignments,
        patch_size_mm=args.patch_size,
        calibration=args.calibration,
        printer=args.printer,
        skip=frozenset(s.strip() for s in args.skip.split(",") if s.strip()),
        allow_failed_checks=args.allow_failed_checks,
        units=args.units,
        element_mm=args.element_mm,
        optimize=args.optimize,
        tolerance_mm=args.tolerance_mm,
        clamps=args.clamps,
        argv=args.argv,
    )
    result = build(args.source, options, _progress(args.quiet))
    for line in warning_lines(result.checks):  # --quiet silences progress, not warnings
        print(line, file=sys.stderr)
    print(result.out)
    return 0


def warning_lines(checks: Sequence[Check]) -> list[str]:
    """The stderr lines of a finished build's ``checks``: failed checks (a build written with
    --allow-failed-checks), then one line per kind of warning (the first one's detail, and how
    many more patches have it): check.json has them all."""
    from shrinkfold.errors import where_patch

    failed = [c for c in checks if c.failed]
    lines = []
    if failed:
        lines.append(
            f"shrinkfold: warning: {len(failed)} checks failed (written because of "
            f"--allow-failed-checks): {failed[0].message()}"
        )
    warnings = [c for c in checks if not c.ok and c.severity == "warning"]
    for name in dict.fromkeys(c.name for c in warnings):
        same = [c for c in warnings if c.name == name]
        first = same[0]
        where = f" at {where_patch(*first.patch)}" if first.patch else ""
        more = f" (and {len(same) - 1} more like it)" if len(same) > 1 else ""
        lines.append(f"shrinkfold: warning: {name}{where}: {first.detail}{more} (check.json)")
    return lines


def _cmd_codes(args: argparse.Namespace) -> int:
    from shrinkfold.build import BuildOptions, load_source, resolve_calibration, resolve_patterns
    from shrinkfold.codes import write_codes

    options = BuildOptions(
        patch_size_mm=args.patch_size, units=args.units, calibration=args.calibration
    )
    _, codes = load_source(args.surface, options)
    calibration, _ = resolve_calibration(codes, args.calibration, str(args.surface))
    write_codes(resolve_patterns(codes, calibration, str(args.surface)), args.out)
    print(args.out)
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from shrinkfold.sim.rerun import simulate_folder

    metrics = simulate_folder(args.out, args.element_mm, _progress(args.quiet))
    print(args.out / "metrics.json")
    if not metrics["converged"]:
        print("shrinkfold: warning: the fold did not converge (metrics.json)", file=sys.stderr)
    return 0


def _cmd_optimize(args: argparse.Namespace) -> int:
    import hashlib
    import json

    from shrinkfold.errors import ShrinkfoldError

    record = args.out / "provenance.json"
    try:
        prov = json.loads(record.read_text(encoding="utf-8"))
        argv = [str(a) for a in prov["command"]]
        at = argv.index("build")
    except (OSError, ValueError, KeyError, TypeError):
        raise ShrinkfoldError(
            f"{args.out}: not a build folder with a provenance.json recording a build "
            f"command; run shrinkfold build SOURCE -o {args.out} first"
        ) from None
    try:  # (argparse reports on stderr and exits: one line here instead)
        with contextlib.redirect_stderr(io.StringIO()):
            build_args = make_parser().parse_args(argv[at:])
    except SystemExit:
        raise ShrinkfoldError(
            f"{record}: cannot read the recorded build command {' '.join(argv[at:])!r}; "
            f"run shrinkfold build SOURCE -o {args.out} again"
        ) from None
    source = recorded_source = Path(build_args.source)
    if not source.is_absolute() and isinstance(prov.get("cwd"), str):
        source = Path(prov["cwd"]) / source  # recorded relative to the build's folder
    if not source.is_file():
        raise ShrinkfoldError(f"{record}: the source {source} is no longer there")
    if hashlib.sha256(source.read_bytes()).hexdigest() != prov.get("source_sha256"):
        raise ShrinkfoldError(
            f"{record}: {source} changed since {args.out} was built; build it again first"
        )
    build_args.source = source
    build_args.out = args.out
    build_args.optimize = True
    build_args.skip = ",".join(s for s in build_args.skip.split(",") if s.strip() != "sim")
    build_args.quiet = args.quiet
    if args.tolerance_mm is not None:
        build_args.tolerance_mm = args.tolerance_mm
    # the rebuilt folder records the build command it is, so that `shrinkfold optimize OUT`
    # runs on it again
    build_args.argv = [
        *argv[: at + 1],
        str(source),
        *_without(argv[at + 1 :], recorded_source, ("-o", "--out", "--skip", "--tolerance-mm")),
        *("-o", str(args.out.resolve()), "--optimize", f"--skip={build_args.skip}"),
    ]
    if build_args.tolerance_mm is not None:
        build_args.argv += ["--tolerance-mm", repr(build_args.tolerance_mm)]
    return _cmd_build(build_args)


def _without(tokens: Sequence[str], source: Path, valued: tuple[str, ...]) -> list[str]:
    """A recorded build command's tokens after ``build`` without SOURCE (its first token
    naming the path ``source``), ``--optimize`` and the options ``valued`` with their values (as
    ``--opt VALUE`` or ``--opt=VALUE``)."""
    out: list[str] = []
    skip_next = False
    seen_source = False
    for token in tokens:
        if skip_next:
            skip_next = False
        elif token in valued:
            skip_next = True
        elif token == "--optimize" or (token.split("=", 1)[0] in valued and "=" in token):
            pass
        elif not seen_source and Path(token) == source:
            seen_source = True
        else:
            out.append(token)
    return out


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from shrinkfold.errors import ShrinkfoldError

    if not args.element_mm > 0 or args.max_evals < 0:
        raise ShrinkfoldError("--element-mm must be > 0 and --max-evals >= 0 (0: no fit)")
    if args.poisson is not None and not 0 <= args.poisson < 0.5:
        raise ShrinkfoldError(f"--poisson {args.poisson}: Poisson's ratio must be in [0, 0.5)")
    from shrinkfold.sim.calibrate import calibrate, results_table

    _, results = calibrate(
        args.measurements,
        args.out,
        args.element_mm,
        args.max_evals,
        _progress(args.quiet),
        synthesize=args.synthesize,
        poisson=args.poisson,
    )
    print(results_table(results))
    return 0


def _cmd_new(args: argparse.Namespace) -> int:
    from shrinkfold.errors import ShrinkfoldError, atomic_write_text
    from shrinkfold.paths import templates_dir

    folder = templates_dir() / "designs"
    template = folder / f"{args.template}.py"
    if not template.is_file():
        names = ", ".join(sorted(p.stem for p in folder.glob("*.py")))
        raise ShrinkfoldError(f"--template {args.template}: no such template (templates: {names})")
    target = Path(args.name if args.name.endswith(".py") else f"{args.name}.py")
    stem = target.stem
    if not stem.isidentifier():
        raise ShrinkfoldError(f"{args.name}: a design name must be a Python identifier")
    if target.exists():
        raise ShrinkfoldError(f"{target}: already exists; choose another name")
    text = template.read_text(encoding="utf-8").replace("{{name}}", stem)
    atomic_write_text(target, text)
    print(target)
    return 0


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is so that it unwinds as on Ctrl-C: atomic outputs
    are cleaned up, and a print blanks the projector and stops the printer (they catch
    KeyboardInterrupt; no ``except Exception`` swallows it)."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


_python_showwarning = warnings.showwarning


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    """Print shrinkfold's own warnings as one line, like its errors; others as Python does."""
    if issubclass(category, ShrinkfoldWarning):
        print(f"shrinkfold: warning: {message}", file=sys.stderr)
    else:
        _python_showwarning(message, category, filename, lineno, file, line)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script and of ``python -m shrinkfold``."""
    parser = make_parser()
    args = parser.parse_args(argv)
    # the command a build records: called in a process of its own (regen, tests), the one given
    args.argv = list(sys.argv) if argv is None else ["shrinkfold", *map(str, argv)]
    # SIGTERM cleans up like Ctrl-C (signal handlers can only be set from the main thread)
    on_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if on_main else None
    try:
        with warnings.catch_warnings():  # restores showwarning for callers of main()
            warnings.simplefilter("default", ShrinkfoldWarning)  # each message once a run
            warnings.showwarning = _show_warning
            return int(args.run(args))
    except Terminated:
        print("shrinkfold: error: terminated (SIGTERM)", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("shrinkfold: error: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        from shrinkfold.errors import ShrinkfoldError

        if args.debug:
            raise
        if isinstance(exc, ShrinkfoldError):
            print(f"shrinkfold: error: {exc}", file=sys.stderr)
        elif isinstance(exc, OSError) and exc.filename is not None:
            # a path that cannot be read or written (a file where a folder should be, a
            # folder given as a file, no such folder, no permission): the path and the reason
            print(f"shrinkfold: error: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        else:
            message = " ".join(str(exc).split()) or "no message"
            print(
                f"shrinkfold: error: internal error {type(exc).__name__}: {message} "
                f"(rerun with --debug for the traceback)",
                file=sys.stderr,
            )
        return 1
    finally:
        if on_main and previous is not None:  # None: a handler set outside Python
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
