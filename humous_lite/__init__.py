"""humous_lite: a Jupyter-first tutorial and reproducibility package for HuMouS
(spatially controlled text-to-motion diffusion).

Start with ``notebooks/00_motion_representation.ipynb``. The layers (the maths at the top level and in
``data/``, ``models/``, ``sampling/``; then ``weights/``, ``evaluation/``, ``workshop/``) and the data flow
from a caption and a hint to joints are in ``docs/design.md``.
"""
__version__ = "0.1.0"

from . import _moved

_moved.install()  # old import paths (humous_lite.refine, humous_lite.zoo, ...) keep working, with a warning
