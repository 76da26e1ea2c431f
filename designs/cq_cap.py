"""A spherical cap as a CadQuery script (the kind CQ-editor runs): a SOURCE with no build().

    side view                          top view (cut film)
    \\_________/  depth 5 mm            +---+---+---+
     <- 27 mm ->  sphere radius         | + | + | + |   dual-axis patches, "up"
                  20.73 mm              +---+---+---+

shrinkfold runs this file through ``cadquery.cqgi``: the constants at the top are its
parameters (``shrinkfold build designs/cq_cap.py --set radius=15``), and the face given to
``show_object`` is the target surface, mapped like any other (``--patch-size`` or the
``patch_size_mm`` constant sets the patch edge). The defaults are the bowl's: a 27 mm disk,
5 mm deep.
"""

import cadquery as cq

radius = 13.5  # radius of the cap's rim circle, mm
depth = 5.0  # depth of the cap, mm
patch_size_mm = 10.0  # patch edge L on the cut film, mm

rho = (radius**2 + depth**2) / (2 * depth)  # sphere radius through the rim and the pole
ball = cq.Workplane("XY").sphere(rho).translate((0, 0, rho))
lens = ball.intersect(cq.Workplane("XY").circle(radius).extrude(depth))
cap = lens.faces("%SPHERE")

show_object(cap)  # noqa: F821 - provided by cqgi
