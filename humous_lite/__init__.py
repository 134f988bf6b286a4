"""humous_lite: a Jupyter-first tutorial and reproducibility package for HuMouS
(spatially controlled text-to-motion diffusion).

Start with ``notebooks/00_motion_representation.ipynb``; the modules follow the data flow in
``DESIGN.md``: ``skeleton`` -> ``representation`` -> ``data`` -> ``viz``.
"""
__version__ = "0.1.0"

from . import _moved

_moved.install()  # old import paths (humous_lite.refine, humous_lite.zoo, ...) keep working, with a warning
