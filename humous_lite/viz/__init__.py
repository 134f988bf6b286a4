"""Visualisation: a pythreejs 3D player (``player``), matplotlib figures for static output (``static``) and
video files (``video``)."""
from .static import plot_against_hint, plot_by_density, plot_frame_strip, plot_trajectory

__all__ = ["plot_against_hint", "plot_by_density", "plot_frame_strip", "plot_trajectory", "save_animation", "show_motion"]


def show_motion(*args, **kwargs):
    """Lazy alias of :func:`humous_lite.viz.player.show_motion` (pythreejs imports only when used)."""
    from .player import show_motion as _show  # lazy: pythreejs and ipywidgets only when asked for
    return _show(*args, **kwargs)


def save_animation(*args, **kwargs):
    """Lazy alias of :func:`humous_lite.viz.video.save_animation` (a GIF or MP4 of a motion)."""
    from .video import save_animation as _save  # lazy: pythreejs and ipywidgets only when asked for
    return _save(*args, **kwargs)
