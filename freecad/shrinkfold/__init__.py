"""shrinkfold's FreeCAD workbench: a self-folding shrink-film sheet as a parametric feature.

``make_sheet(doc, "designs/bowl.py", **params)`` adds a ``SelfFoldingSheet``; ``doc.recompute()``
runs the shrinkfold pipeline in the project's own Python and shows film and resin bodies.
"""

from .feature import SelfFoldingSheet, body_shapes, make_sheet
from .runner import PipelineError

__all__ = ["PipelineError", "SelfFoldingSheet", "body_shapes", "make_sheet"]
__version__ = "0.1.0"
