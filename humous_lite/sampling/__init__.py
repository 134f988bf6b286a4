"""Sampling: the text-to-motion pipeline, the guided samplers and the paper's noise refinement (Sec. 3.4)."""
from .setup import CFG_SCALE  # noqa: F401
