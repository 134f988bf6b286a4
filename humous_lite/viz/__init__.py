"""Visualisation: a pythreejs 3D player (``player``) and matplotlib figures for static output (``static``)."""
from .static import plot_frame_strip, plot_trajectory

__all__ = ["plot_frame_strip", "plot_trajectory", "show_motion"]


def show_motion(*args, **kwargs):
    """Lazy alias of :func:`humous_lite.viz.player.show_motion` (pythreejs imports only when used)."""
    from .player import show_motion as _show
    return _show(*args, **kwargs)
