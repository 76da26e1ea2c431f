"""The built sheet as a ``cadquery.Assembly`` for CadQuery users (``show_object`` in CQ-editor).

    from shrinkfold.cad import sheet_assembly
    show_object(sheet_assembly(layout))      # film grey, top resin yellow, bottom resin orange

cadquery is imported when called (it is heavy), so ``shrinkfold.cad`` stays as cheap as before.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from shrinkfold.cad.sheet import SheetBodies, build_sheet

if TYPE_CHECKING:
    from shrinkfold.layout import Layout

#: Body colours (r, g, b in 0..1), the same as the FreeCAD workbench's.
BODY_COLORS = {
    "film": (0.75, 0.75, 0.78),
    "resin_top": (0.95, 0.78, 0.15),
    "resin_bottom": (0.9, 0.55, 0.1),
}


def sheet_assembly(sheet: Layout | SheetBodies, name: str = "sheet") -> Any:
    """A ``cadquery.Assembly`` named ``name`` with one coloured child per body (film,
    resin_top, resin_bottom; a side without resin is left out), built from a layout or from
    the bodies :func:`shrinkfold.cad.build_sheet` made of it (mm, CONTRACT frame)."""
    import cadquery as cq

    bodies = sheet if isinstance(sheet, SheetBodies) else build_sheet(sheet)
    assembly = cq.Assembly(name=name)
    for body_name, body in bodies.items():
        shape = cq.Shape.cast(body.wrapped)
        assembly.add(shape, name=body_name, color=cq.Color(*BODY_COLORS[body_name]))
    return assembly
