"""Chained motion in 3D scenes (paper Sec. 3.5): rooms, floor occupancy, A* paths, waypoints, chaining."""
from .astar import NoPathError, path_length, resample, segment_is_free, smooth_path
from . import astar  # the module, callable as its function (see astar._CallableModule)
from .chain import ChainResult, chain, synthesize_segments
from .occupancy import Occupancy, floor_occupancy, mesh_footprint
from .plan import ActionPoint, ChainPlan, Segment, default_action_points, plan_chain, to_canonical, to_scene
from .rooms import export_glb, furnished_room, load_scene, random_room, scene_meshes

__all__ = ["NoPathError", "astar", "path_length", "resample", "segment_is_free", "smooth_path", "ChainResult", "chain",
           "synthesize_segments", "Occupancy", "floor_occupancy", "mesh_footprint", "ActionPoint", "ChainPlan",
           "Segment", "plan_chain", "to_canonical", "to_scene", "default_action_points", "export_glb",
           "furnished_room", "load_scene", "random_room", "scene_meshes"]
