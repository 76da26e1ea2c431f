"""Target surface -> flat film -> folding codes (paper Sec. 2 and 4; docs/surface.md).

One responsibility per module:

* :mod:`~shrinkfold.surface.mesh`: the triangle surface every loader returns, and units.
* :mod:`~shrinkfold.surface.loaders`: one module per input format, registered in one table.
* :mod:`~shrinkfold.surface.analytic`: height fields z(x, y) and parametric maps for design scripts.
* :mod:`~shrinkfold.surface.validate`: disk topology, repairs, one-line reasons.
* :mod:`~shrinkfold.surface.flatten`: LSCM, ARAP (or, for a clamped dome, a similarity per
  triangle within the clamps' reach), rigid fit onto the xy projection, distortion.
* :mod:`~shrinkfold.surface.measure`: the paper's per-patch caliper rule (Fig. 16).
* :mod:`~shrinkfold.surface.mapper`: the chain, shrink compensation and the patch grid.
* :mod:`~shrinkfold.surface.outputs`: ``target.ply``, ``distortion.png``, warning checks.

Importing this package is cheap (no numpy): the modules are imported where they are used.
"""
