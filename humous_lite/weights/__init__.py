"""Weights: the shipped checkpoints (``checkpoints/``), their registry (``zoo``), file I/O (``io``) and the recipes that made them."""
