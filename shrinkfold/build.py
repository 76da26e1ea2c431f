"""``shrinkfold build``: source -> codes -> layout -> checks -> CAD -> files, atomically.

The stages are functions of the modules they name; this module only sequences them, reports
progress and writes the build folder of CONTRACT into a temporary sibling that replaces OUT when
everything succeeded.
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from shrinkfold.calibration import Calibration, assign_patterns, load_calibration
from shrinkfold.checks import Check, first_failure, layout_checks, simulation_check, summary
from shrinkfold.codes import (
    Codes,
    codes_to_json,
    parse_codes,
    read_codes,
    with_clamp,
    write_codes,
)
from shrinkfold.design import run_design_script
from shrinkfold.errors import (
    ShrinkfoldError,
    atomic_directory,
    atomic_write_text,
    check_positive_mm,
)
from shrinkfold.layout import (
    Layout,
    attach_clamps,
    layout_from_codes,
    phase_lines,
    place_on_film,
    with_outline_clipping,
    write_layout,
)

SURFACE_SUFFIXES: Final = (".stl", ".obj", ".ply", ".step", ".stp", ".brep")
SKIPPABLE: Final = ("sim", "masks", "report")

if TYPE_CHECKING:
    from shrinkfold.surface.mapper import SurfaceMap


@dataclass
class BuildOptions:
    """Everything ``shrinkfold build`` takes besides SOURCE (CONTRACT command line)."""

    out: Path | None = None
    assignments: Sequence[str] = ()
    patch_size_mm: float | None = None
    calibration: str | None = None
    printer: str | None = None
    skip: frozenset[str] = frozenset()
    allow_failed_checks: bool = False
    units: str = "mm"
    element_mm: float | None = None
    optimize: bool = False
    #: with ``optimize``: stop at this max distance to the target, mm (None: 2 % of its diameter)
    tolerance_mm: float | None = None
    #: metric control: two-sided clamps where a doubly curved target must shrink less
    clamps: bool = True
    argv: Sequence[str] = field(default_factory=lambda: list(sys.argv))


@dataclass(frozen=True)
class BuildResult:
    out: Path
    codes: Codes
    layout: Layout
    checks: list[Check]
    seconds: float

    @property
    def ok(self) -> bool:
        return not any(c.failed for c in self.checks)


Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    return None


def load_source(source: Path, options: BuildOptions) -> tuple[str, Codes]:
    """Turn SOURCE into (design name, codes without resolved patterns).

    Raises:
        ShrinkfoldError: missing/folder SOURCE, unknown kind, bad script or codes.
    """
    if options.patch_size_mm is not None and not 0 < options.patch_size_mm < float("inf"):
        raise ShrinkfoldError(
            f"--patch-size {options.patch_size_mm:g}: the patch size must be a positive "
            f"number of mm"
        )
    from shrinkfold.surface.state import begin

    # forget an earlier source's surface mapping
    begin(options.calibration, options.units, options.clamps)
    if not source.exists():
        raise ShrinkfoldError(f"{source}: no such file")
    if source.is_dir():
        raise ShrinkfoldError(f"{source}: is a folder; SOURCE is a design script, codes or surface")
    suffix = source.suffix.lower()
    if suffix == ".py":
        assignments = list(options.assignments)
        if options.patch_size_mm is not None:
            assignments.append(f"patch_size_mm={options.patch_size_mm!r}")
        if _is_cadquery_script(source):  # CONTRACT: a .py without build() is a cqgi script
            design = _run_cadquery_script(source, assignments)
        else:
            design = run_design_script(source, assignments)
        # The same validation as a codes file, so a design cannot build what a file could not.
        codes = parse_codes(codes_to_json(design.codes()), f"{source} (its codes)")
        return design.name, with_outline_clipping(codes, f"{source} (its codes)", warn=False)
    if suffix == ".json":
        if options.assignments:
            raise ShrinkfoldError(f"--set: {source} is a codes file, it has no parameters")
        codes = read_codes(source)
        if options.patch_size_mm is not None and options.patch_size_mm != codes.patch_size_mm:
            raise ShrinkfoldError(
                f"--patch-size {options.patch_size_mm:g}: {source} is laid out on "
                f"{codes.patch_size_mm:g} mm patches; a codes file's grid cannot be resized"
            )
        return source.stem, with_outline_clipping(codes, str(source))
    if suffix in SURFACE_SUFFIXES:
        if options.assignments:
            raise ShrinkfoldError(f"--set: {source} is a surface file, it has no parameters")
        from shrinkfold.surface.mapper import map_file

        mapped = map_file(source, patch_size_mm=options.patch_size_mm, units=options.units)
        return mapped.name, mapped.codes
    raise ShrinkfoldError(
        f"{source}: unknown SOURCE kind {suffix or '(no suffix)'!r}; expected a design script "
        f"(.py), a codes file (.json) or a surface ({', '.join(SURFACE_SUFFIXES)})"
    )


def _is_cadquery_script(source: Path) -> bool:
    """True for a ``.py`` SOURCE without a top-level ``build`` (CQ-editor's kind of script)."""
    import ast

    try:
        tree = ast.parse(source.read_text(encoding="utf-8"), str(source))
    except SyntaxError:
        return False  # run_design_script reports it with file and line
    return not any(
        isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.name == "build"
        for node in tree.body
    )


def _run_cadquery_script(source: Path, assignments: Sequence[str]) -> Any:
    """Run a CadQuery script through ``cadquery.cqgi``: its top-level constants are the
    parameters (``--set``), what it ``show_object``-s (a face, shell or a workplane of them) is
    the target surface; ``patch_size_mm`` (a parameter or ``--patch-size``, default 10) the
    patch edge. Returns a :class:`shrinkfold.design.Design`.

    Raises:
        ShrinkfoldError: a syntax error or an exception in the script (file and line), a bad
            ``--set``, or nothing / a solid shown.
    """
    import traceback

    from cadquery import cqgi

    from shrinkfold.design import Design, Parameter, parse_overrides

    try:
        model = cqgi.parse(source.read_text(encoding="utf-8"))  # type: ignore[no-untyped-call]
    except SyntaxError as exc:
        raise ShrinkfoldError(f"{source} line {exc.lineno}: SyntaxError: {exc.msg}") from None
    declared = [
        Parameter(name, type(p.default_value), p.default_value)
        for name, p in model.metadata.parameters.items()
        if type(p.default_value) in (bool, int, float, str)
    ]
    values = parse_overrides(declared, assignments, str(source))
    result = model.build(build_parameters=values)
    if not result.success:
        failure = result.exception
        line = None
        for frame in traceback.extract_tb(getattr(failure, "__traceback__", None)):
            if frame.filename == cqgi.CQSCRIPT:
                line = frame.lineno
        where = f"{source} line {line}" if line else str(source)
        message = " ".join(str(failure).split())
        raise ShrinkfoldError(f"{where}: {type(failure).__name__}: {message}")
    shapes: list[Any] = []
    for shown in result.results:
        obj = shown.shape
        shapes += obj.vals() if hasattr(obj, "vals") else [obj]
    import build123d as bd

    faces: list[bd.Face] = []
    for shape in shapes:
        kind = type(shape).__name__
        if kind in ("Solid", "CompSolid") or not hasattr(shape, "Faces"):
            raise ShrinkfoldError(
                f"{source}: show_object({kind}): show the target surface (a cadquery Face, "
                f"Shell or a Workplane of faces), not a {kind.lower()}"
            )
        faces += [bd.Face(f.wrapped) for f in shape.Faces()]
    if not faces:
        raise ShrinkfoldError(
            f"{source}: defines no build(**params) function, and run as a CadQuery script it "
            f"showed nothing (a design script returns a shrinkfold.Design from build(); a "
            f"CadQuery script passes its target surface to show_object())"
        )
    env = getattr(result, "env", {}) or {}
    patch = values.get("patch_size_mm", env.get("patch_size_mm", 10.0))
    target = faces[0] if len(faces) == 1 else bd.Shell(faces)
    return Design(name=source.stem, patch_size_mm=float(patch), target=target)


def resolve_calibration(
    codes: Codes, spec: str | None, source: str = ""
) -> tuple[Calibration, list[Check]]:
    """The calibration a build uses, scaled to the codes' patch size, and a pin check.

    Raises:
        ShrinkfoldError: no such calibration, or a patch size it does not cover; named after
            ``source`` (the codes' file or design) where the codes chose them, not an option.
    """
    where = f"{source}: " if source else ""
    try:
        calibration = load_calibration(spec or codes.calibration.name)
    except ShrinkfoldError as exc:
        raise ShrinkfoldError(f"{where if spec is None else ''}{exc}") from None
    try:
        scaled = calibration.for_patch_size(codes.patch_size_mm)
    except ShrinkfoldError as exc:
        raise ShrinkfoldError(f"{where}{exc}") from None
    checks = []
    pinned = codes.calibration.sha256
    if pinned and pinned != calibration.sha256:
        checks.append(
            Check(
                "calibration_match",
                False,
                f"codes were made with calibration {codes.calibration.name!r} sha256 "
                f"{pinned[:12]}..., this build uses {calibration.name!r} "
                f"{calibration.sha256[:12]}...; explicit patterns are kept as written",
                severity="warning",
            )
        )
    return scaled, checks


def _simulate(
    folder: Path,
    codes: Codes,
    layout: Layout,
    calibration: Calibration,
    options: BuildOptions,
    progress: Progress,
    name: str,
) -> list[Check]:
    """The fold simulation stage; a solve that does not converge is a warning, never hidden."""
    from shrinkfold.sim.stage import SimSettings, run_simulation_stage

    element = options.element_mm
    if element is None:  # the default edge, refined (never coarsened) to resolve the finest bar
        from shrinkfold.sim.mesh import narrowest_feature

        narrow = narrowest_feature(layout)
        element = SimSettings.element_mm
        if narrow is not None and narrow[0] + 2e-3 < element:
            element = max(0.05, int(narrow[0] * 100) / 100)
            progress(f"simulation: {element:g} mm elements to resolve a {narrow[0]:.3f} mm bar")
    settings = SimSettings(element_mm=element)
    metrics = run_simulation_stage(folder, codes, layout, calibration, settings, progress, name)
    return [
        simulation_check(bool(metrics["converged"]), metrics["iterations"], settings.max_iterations)
    ]


def _optimize(
    source: Path, codes: Codes, calibration: Calibration, options: BuildOptions, progress: Progress
) -> tuple[Codes, Any]:
    """``--optimize``: the closed loop on the whole part against the mapped target surface."""
    if "sim" in options.skip:
        raise ShrinkfoldError("--optimize needs the fold simulation: drop 'sim' from --skip")
    from shrinkfold.surface.mapper import current

    mapping = current()
    if mapping is None:
        raise ShrinkfoldError(
            f"--optimize: {source} gives no target surface (a codes-only source); "
            f"optimisation needs a surface to fold toward"
        )
    from shrinkfold.sim.optimize import Cut, OptimizeSettings, optimize

    settings = OptimizeSettings(
        element_mm=(
            OptimizeSettings.element_mm if options.element_mm is None else options.element_mm
        ),
        tolerance_mm=options.tolerance_mm,
    )
    target = (mapping.surface.vertices, mapping.surface.faces)
    remapped: dict[Cut, SurfaceMap] = {}

    def remap(cut: Cut) -> Codes:
        """The target mapped again with another cut, its patterns (and clamps) assigned as
        above (the mapper's calibration, unscaled, as for the first mapping)."""
        from shrinkfold.surface.mapper import map_surface

        again = map_surface(
            mapping.surface,
            name=mapping.name,
            patch_size_mm=codes.patch_size_mm,
            film=codes.film,
            record=False,
            metric=options.clamps,
            cut_stretch=cut.stretch,
            within_reach=cut.within_reach,
        )
        # a stretch is tried on one-axis parts only, which metric control never clamps
        assert cut.stretch is None or not again.clamps
        remapped[cut] = again
        return resolve_patterns(again.codes, calibration, str(source), again)

    from shrinkfold.surface.mapper import WITHIN_REACH_CUT

    dome = mapping.kept_cut == WITHIN_REACH_CUT
    result = optimize(codes, calibration, target, settings, progress, remap, dome)
    if result.cut is not None:
        # the kept codes are the other cut's: its mapping is the one the build's flattening
        # figures, distortion picture, clamp checks and saddle notes describe
        from shrinkfold.surface import state

        state.record(remapped[result.cut])
    return result.codes, result


def provenance(source: Path, options: BuildOptions, calibration: Calibration) -> dict[str, Any]:
    def version(pkg: str) -> str | None:
        try:
            return metadata.version(pkg)
        except metadata.PackageNotFoundError:
            return None

    return {
        "command": list(options.argv),
        "cwd": str(Path.cwd()),  # what a relative SOURCE in the command is relative to
        "source": str(source),
        "source_sha256": hashlib.sha256(source.read_bytes()).hexdigest(),
        "calibration": {"name": calibration.name, "sha256": calibration.sha256},
        "versions": {
            "shrinkfold": version("shrinkfold"),
            "python": platform.python_version(),
            **{
                pkg: version(pkg)
                for pkg in ("numpy", "build123d", "cadquery-ocp", "manifold3d", "pillow")
            },
        },
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def resolve_patterns(
    codes: Codes, calibration: Calibration, source: str, mapping: SurfaceMap | None = None
) -> Codes:
    """Every missing pattern chosen from phi (the calibration's lookup), and those of clipped
    patches moved onto the film the outline keeps; explicit patterns stay as written. For a
    surface source, the metric control's two-sided clamps (docs/patterns.md) join the chosen
    patterns: ``mapping``'s (default the build's current one)."""
    from shrinkfold.surface.mapper import current

    chosen = [p.key for p in codes.patches if p.pattern is None]
    codes = place_on_film(phase_lines(assign_patterns(codes, calibration, source), chosen), chosen)
    mapping = mapping or current()
    if mapping is None or not mapping.clamps:
        return codes
    # metric control's clamps (surface sources only) join the patterns the lookup chose
    return attach_clamps(codes, {k: e for k, e in mapping.clamps.items() if k in chosen})


def clamp_checks(codes: Codes) -> list[Check]:
    """A warning for every clamp the surface mapping asked for and the codes do not carry (a
    pattern given by hand, or no edge that keeps the 0.5 mm rules): the cut film is scaled for
    the clamps (1 / (R g)), so such a patch shrinks more than the layout assumes."""
    from shrinkfold.surface.mapper import current

    mapping = current()
    if mapping is None or not mapping.clamps:
        return []
    have = {p.key for p in codes.patches if p.pattern is not None and p.pattern.clamp_mm}
    missing = sorted(set(mapping.clamps) - have)
    if not missing:
        return [Check("clamps", True, f"{len(have)} patches carry the clamp metric control chose")]
    return [
        Check(
            "clamps",
            False,
            f"metric control asked for a {mapping.clamps[k]:g} mm clamp here and the pattern has "
            f"none; the cut film is scaled for it (g {mapping.gain:.4f}), so this patch will "
            f"shrink about {100 * (mapping.gain - 1):.1f} % more than the layout assumes",
            k,
            severity="warning",
        )
        for k in missing
    ]


def strip_clamps(codes: Codes) -> Codes:
    """``codes`` without any two-sided clamp (``--no-clamps`` on a codes file)."""
    return codes.with_patches(
        replace(p, pattern=with_clamp(p.pattern, None)) if p.pattern is not None else p
        for p in codes.patches
    )


def build(source: Path | str, options: BuildOptions, progress: Progress = _quiet) -> BuildResult:
    """Run the whole chain for SOURCE and write the build folder.

    Raises:
        ShrinkfoldError: bad input, or a failed check without ``allow_failed_checks``. OUT is
            then left as it was.
    """
    from shrinkfold.masks.profile import load_profile

    started = time.monotonic()
    source = Path(source)
    unknown = set(options.skip) - set(SKIPPABLE)
    if unknown:
        raise ShrinkfoldError(
            f"--skip {','.join(sorted(unknown))}: unknown stage; stages: {', '.join(SKIPPABLE)}"
        )
    if options.tolerance_mm is not None:
        if not options.optimize:
            raise ShrinkfoldError("--tolerance-mm sets the stop of --optimize: add --optimize")
        check_positive_mm("--tolerance-mm", options.tolerance_mm)
    if options.element_mm is not None:  # before any stage runs, not when the mesh is made
        check_positive_mm("--element-mm", options.element_mm)
    if options.units != "mm" and source.suffix.lower() in (".py", ".json"):
        raise ShrinkfoldError(
            f"--units {options.units}: {source} is in mm by definition (units apply to surfaces)"
        )
    progress(f"reading {source}")
    name, codes = load_source(source, options)
    out = Path(options.out) if options.out else Path("build") / name
    calibration, checks = resolve_calibration(codes, options.calibration, str(source))
    codes = resolve_patterns(codes, calibration, str(source))
    if not options.clamps:
        codes = strip_clamps(codes)
    optimized = None
    if options.optimize:
        codes, optimized = _optimize(source, codes, calibration, options, progress)
    profile = load_profile(options.printer)
    progress(f"layout: {len(codes.patches)} patches of {codes.patch_size_mm:g} mm")
    layout = layout_from_codes(codes)
    from shrinkfold.masks.registration import with_registration

    layout = with_registration(layout)  # holes in the film to align it on the printer
    checks += layout_checks(codes, layout, calibration, profile.field_mm, profile.name)
    from shrinkfold.surface.outputs import surface_checks

    checks += surface_checks()  # flattening figures, saddle warnings (surface targets only)
    checks += clamp_checks(codes)

    progress("CAD: film and resin bodies (build123d)")
    from shrinkfold.cad.manifold_check import manifold_checks
    from shrinkfold.cad.sheet import build_sheet, export_sheet

    bodies = build_sheet(layout)
    cad_checks, _ = manifold_checks(bodies, layout)
    checks += cad_checks
    failure = first_failure(checks)
    if failure is not None and not options.allow_failed_checks:
        raise failure

    with atomic_directory(out) as tmp:
        progress("writing codes, layout, STEP and STL")
        write_codes(codes, tmp / "codes.json")
        write_layout(layout, tmp / "layout.json")
        export_sheet(bodies, tmp, name)
        from shrinkfold.cad.scad import write_scad

        write_scad(layout, tmp, name)  # design.scad: the same bodies for OpenSCAD
        if "masks" not in options.skip:
            from shrinkfold.masks.stage import write_masks

            checks += write_masks(tmp, layout, profile, progress, bodies=bodies, design=name)
        from shrinkfold.surface.outputs import write_surface_outputs

        write_surface_outputs(tmp)  # target.ply, distortion.png (surface targets only)
        if "sim" not in options.skip:
            checks += _simulate(tmp, codes, layout, calibration, options, progress, name)
        if optimized is not None:
            from shrinkfold.sim.optimize import write_optimization

            checks += write_optimization(tmp, optimized, name)
        atomic_write_text(tmp / "check.json", json.dumps(summary(checks), indent=1) + "\n")
        atomic_write_text(tmp / "calibration.toml", calibration.text)
        from shrinkfold.report.codes_map import write_codes_map

        write_codes_map(
            codes, layout, tmp, f"{name}: folding codes ({codes.patch_size_mm:g} mm patches)"
        )
        atomic_write_text(
            tmp / "provenance.json",
            json.dumps(provenance(source, options, calibration), indent=1) + "\n",
        )
        if "report" not in options.skip:  # last: it shows the files written above
            from shrinkfold.report.html import write_report

            progress("report.html")
            write_report(tmp, name)
    seconds = time.monotonic() - started
    progress(f"done in {seconds:.1f} s")
    return BuildResult(out=out, codes=codes, layout=layout, checks=checks, seconds=seconds)
