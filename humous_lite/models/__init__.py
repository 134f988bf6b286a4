"""Denoisers: the MDM-style text-to-motion transformer (``mdm``); the spatial branch arrives in ``controlnet``."""
