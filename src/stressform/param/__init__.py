"""Field-aligned parametrizations and the extraction of their integer iso-lines as cell layouts.

- :mod:`stressform.param.seamless` -- seamless global parametrization aligned with a cross field
  (mixed-integer quadrangulation, Bommes et al. 2009).
- :mod:`stressform.param.extract` -- integer iso-lines of a piecewise-linear map on a triangle
  mesh and the cells they bound (reused in 3D by the truss method).
- :mod:`stressform.param.layout` -- :func:`quad_layout` and the :class:`Layout` it returns.
"""

from stressform.param.extract import IsoCells, integer_isoline_cells
from stressform.param.layout import Layout, layout_from_cells, quad_layout
from stressform.param.seamless import SeamlessMap, seamless_parametrization

__all__ = ["IsoCells", "Layout", "SeamlessMap", "integer_isoline_cells", "layout_from_cells",
           "quad_layout", "seamless_parametrization"]
