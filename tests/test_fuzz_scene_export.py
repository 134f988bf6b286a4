"""Hostile inputs to scenes, the chain planner, the HumanML3D reader, motion export and figures, by class.

Each row of ``CASES`` is (id, call, regex): the call must raise a ``ValueError`` whose message matches the
regex and names the argument given. The classes: non-finite geometry (NaN and inf in every geometric
argument and mesh input), values that overflow once normalised, finite but absurd knobs, and wrong-typed
containers (a string, a dict or None where a list goes). ``GOOD`` lists odd inputs that are valid, each
with the result it must give.
"""
from __future__ import annotations

import shutil
import warnings
from functools import lru_cache
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import trimesh

from humous_lite import export
from humous_lite.data import stub_path
from humous_lite.data.hints import Hint
from humous_lite.data.humanml3d import HumanML3D
from humous_lite.data.synthetic import build_dataset, generate_dataset, generate_motion, split_names
from humous_lite.sampling.refine import RefineConfig
from humous_lite.scene import (ActionPoint, astar, chain, export_glb, floor_occupancy, furnished_room, load_scene,
                               mesh_footprint, path_length, plan_chain, random_room, resample, segment_is_free,
                               smooth_path, to_canonical, to_scene)
from humous_lite.scene.rooms import room_shell
from humous_lite.viz.static import plot_frame_strip, plot_trajectory
from humous_lite.viz.video import save_animation

NAN, INF = float("nan"), float("inf")
START = (3.0, 2.0)


# ------------------------------------------------------------------------------------------ inputs
@lru_cache(maxsize=None)
def _occ():
    return floor_occupancy(furnished_room())


def _sit(**kw):
    return ActionPoint(**{"joint": "pelvis", "position": (-2.4, 0.5, -1.15), "text": "a person sits down", **kw})


def _plan(**kw):
    args = {"occupancy": _occ(), "start_xz": START, "action_points": [_sit()], **kw}
    return plan_chain(**args)


@lru_cache(maxsize=None)
def _joints_cached():
    return np.load(sorted((stub_path() / "new_joints").glob("*.npy"))[0])[:8].astype(np.float64)


def _joints(scale=1.0, dtype=None):
    j = _joints_cached() * scale
    return j.astype(dtype) if dtype is not None else j.copy()


def _hints(value=None, frame=3, joint=0, on_mask=True):
    pos, mask = np.zeros((8, 22, 3)), np.zeros((8, 22), bool)
    mask[frame, joint] = on_mask
    pos[frame, joint] = _joints_cached()[frame, joint]
    if value is not None:
        pos[frame, joint, 1] = value
    return pos, mask


def _room_with(name="shelf", index=0, axis=0, value=INF, transform=None):
    scene = furnished_room()
    if transform is not None:
        scene.graph.update(name, matrix=transform)
        return scene
    g = scene.geometry[name]
    v = g.vertices.copy()
    v[index, axis] = value
    g.vertices = v
    return scene


def _bad_faces():
    scene = trimesh.Scene()
    room_shell(scene, 4.0, 4.0)
    box = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0]], faces=[[0, 1, 7]], process=False)
    scene.add_geometry(box, node_name="crate", geom_name="crate")
    return scene


def _obj(tmp: Path, text: str, name: str = "mesh.obj") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


_OBJ_NAN = "v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 1 1\nf 1 2 3\nf 1 2 4\n"
_OBJ_INF = "v 0 0 0\nv 1 0 0\nv 0 inf 0\nv 0 1 1\nf 1 2 3\nf 1 2 4\n"


def _dataset(tmp: Path, change) -> Path:
    """A small copy of the stub's val split (its clips, Mean and Std), changed by ``change(root, first_id)``."""
    src = stub_path()
    root = Path(tmp) / f"ds{len(list(Path(tmp).glob('ds*')))}"
    names = (src / "val.txt").read_text().split()
    for sub in ("new_joint_vecs", "texts"):
        (root / sub).mkdir(parents=True)
        for n in names:
            ext = ".npy" if sub == "new_joint_vecs" else ".txt"
            shutil.copy(src / sub / f"{n}{ext}", root / sub / f"{n}{ext}")
    for f in ("Mean.npy", "Std.npy", "val.txt"):
        shutil.copy(src / f, root / f)
    change(root, names[0])
    return root


def _set_stat(name, channel, value):
    def change(root, _):
        a = np.load(root / name)
        a[channel] = value
        np.save(root / name, a.astype(np.float32))
    return change


def _set_feature(value, dtype=np.float32):
    def change(root, first):
        path = root / "new_joint_vecs" / f"{first}.npy"
        a = np.load(path).astype(dtype)
        a[3, 5] = value
        np.save(path, a)
    return change


def _text(line):
    return lambda root, first: (root / "texts" / f"{first}.txt").write_text(line + "\n")


def _read(tmp, change, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = HumanML3D(_dataset(tmp, change), "val", **kw)
        return [ds[i]["motion"] for i in range(len(ds))]


def _plan_mutated():
    p = _sit()
    p.text = None  # a dataclass field changed after the check in __post_init__
    return _plan(action_points=[p])


# ------------------------------------------------------------------------------------------ the table
# (id, call(f) -> anything, regex the ValueError must match); f.tmp is a folder of this module
CASES = [
    # non-finite and out-of-range geometry: scenes and meshes
    ("occupancy inf vertex", lambda f: floor_occupancy(_room_with("shelf", 0, 0, INF)),
     r"^scene: geometry 'shelf': expected finite vertex coordinates .* the first vertex 0: \[inf"),
    ("occupancy inf vertex, explicit bounds", lambda f: floor_occupancy(_room_with("shelf", 0, 2, INF), bounds=((-4, -3), (4, 3))),
     r"^scene: geometry 'shelf': expected finite vertex"),
    ("occupancy NaN vertex", lambda f: floor_occupancy(_room_with("sofa", 3, 1, NAN)), r"^scene: geometry 'sofa': expected finite vertex"),
    ("occupancy -inf vertex on the excluded floor", lambda f: floor_occupancy(_room_with("floor", 0, 0, -INF)),
     r"^scene: geometry 'floor': expected finite vertex"),
    ("occupancy vertex 1e300", lambda f: floor_occupancy(_room_with("table", 0, 0, 1e300)), r"^scene: geometry 'table': expected vertices within 10000 m"),
    ("occupancy NaN node transform", lambda f: floor_occupancy(_room_with("sofa", transform=np.full((4, 4), NAN))),
     r"^scene: node 'sofa' has a transform with NaN"),
    ("occupancy transform moves a mesh 1e9 m", lambda f: floor_occupancy(_room_with("sofa", transform=trimesh.transformations.translation_matrix([1e9, 0, 0]))),
     r"^scene: geometry 'sofa' \(placed by its node\): expected vertices within"),
    ("occupancy face index past the vertices", lambda f: floor_occupancy(_bad_faces()), r"^scene: geometry 'crate': expected faces indexing vertices 0\.\.2"),
    ("occupancy scene None", lambda f: floor_occupancy(None), r"^scene: expected a trimesh.Scene, got NoneType"),
    ("load_scene .obj with a NaN face", lambda f: load_scene(_obj(f.tmp, _OBJ_NAN, "nan.obj")),
     r"^path: '.*nan\.obj': geometry 'nan\.obj': expected finite vertex coordinates .* vertex 2: \[nan"),
    ("load_scene .obj with an inf vertex", lambda f: load_scene(_obj(f.tmp, _OBJ_INF, "inf.obj")), r"^path: '.*inf\.obj': geometry"),
    ("load_scene .obj in millimetres of a 50 m hall", lambda f: load_scene(_obj(f.tmp, "v 0 0 0\nv 50000 0 0\nv 0 1 0\nf 1 2 3\n", "mm.obj")),
     r"^path: '.*mm\.obj': geometry .*within 10000 m"),
    ("load_scene path None", lambda f: load_scene(None), r"^path: expected a file name, got NoneType"),
    ("load_scene path a list", lambda f: load_scene(["a.obj"]), r"^path: expected a file name, got list"),
    ("mesh_footprint inf vertex", lambda f: mesh_footprint(trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, INF, 0]], [[0, 1, 2]], process=False), 0, 1),
     r"^mesh: expected finite vertex"),
    ("mesh_footprint low NaN", lambda f: mesh_footprint(trimesh.creation.box(), NAN, 1.0), r"^low: expected a finite number, got nan"),
    ("mesh_footprint high inf", lambda f: mesh_footprint(trimesh.creation.box(), 0.0, INF), r"^high: expected a finite number, got inf"),
    ("mesh_footprint low >= high", lambda f: mesh_footprint(trimesh.creation.box(), 1.0, 0.5), r"^low, high: expected heights with low < high"),
    ("mesh_footprint a scene", lambda f: mesh_footprint(furnished_room(), 0.0, 1.0), r"^mesh: expected a trimesh.Trimesh, got Scene"),
    # floor_occupancy knobs: non-finite, absurd, wrong type
    ("occupancy cell inf (was a 0 x 0 grid)", lambda f: floor_occupancy(furnished_room(), cell=INF), r"^cell: expected a finite number, got inf"),
    ("occupancy cell NaN", lambda f: floor_occupancy(furnished_room(), cell=NAN), r"^cell: expected a finite number, got nan"),
    ("occupancy cell 0", lambda f: floor_occupancy(furnished_room(), cell=0), r"^cell: expected a positive number of metres, got 0"),
    ("occupancy cell 1e-5 (an 8e11-cell grid)", lambda f: floor_occupancy(furnished_room(), cell=1e-5), r"^cell: expected a cell size giving at most 4000000 cells"),
    ("occupancy cell a string", lambda f: floor_occupancy(furnished_room(), cell="0.1"), r"^cell: expected a finite number, got '0.1'"),
    ("occupancy cell True", lambda f: floor_occupancy(furnished_room(), cell=True), r"^cell: expected a finite number, got True"),
    ("occupancy body_radius NaN (skipped the inflation)", lambda f: floor_occupancy(furnished_room(), body_radius=NAN), r"^body_radius: expected a finite number, got nan"),
    ("occupancy body_radius inf (shapely's message)", lambda f: floor_occupancy(furnished_room(), body_radius=INF), r"^body_radius: expected a finite number, got inf"),
    ("occupancy body_radius negative", lambda f: floor_occupancy(furnished_room(), body_radius=-0.1), r"^body_radius: expected metres from 0 to 2, got -0.1"),
    ("occupancy body_radius 50 m", lambda f: floor_occupancy(furnished_room(), body_radius=50.0), r"^body_radius: expected metres from 0 to 2, got 50.0"),
    ("occupancy head_height NaN", lambda f: floor_occupancy(furnished_room(), head_height=NAN), r"^head_height: expected a finite number, got nan"),
    ("occupancy head_height inf", lambda f: floor_occupancy(furnished_room(), head_height=INF), r"^head_height: expected a finite number, got inf"),
    ("occupancy step_height NaN (was accepted)", lambda f: floor_occupancy(furnished_room(), step_height=NAN), r"^step_height: expected a finite number, got nan"),
    ("occupancy step_height inf", lambda f: floor_occupancy(furnished_room(), step_height=INF), r"^step_height: expected a finite number, got inf"),
    ("occupancy step_height above head", lambda f: floor_occupancy(furnished_room(), step_height=2.0), r"^step_height: expected metres >= 0 and below head_height = 1.8"),
    ("occupancy bounds NaN", lambda f: floor_occupancy(furnished_room(), bounds=((NAN, 0), (1, 1))), r"^bounds: expected .* finite max > min"),
    ("occupancy bounds inf", lambda f: floor_occupancy(furnished_room(), bounds=((0, 0), (INF, 1))), r"^bounds: expected .* finite max > min"),
    ("occupancy bounds strings", lambda f: floor_occupancy(furnished_room(), bounds=(("a", "b"), ("c", "d"))), r"^bounds: expected .* as real numbers, got text"),
    ("occupancy bounds ragged", lambda f: floor_occupancy(furnished_room(), bounds=((0, 0), (1,))), r"^bounds: expected \(\(xmin, zmin\), \(xmax, zmax\)\)"),
    ("occupancy bounds a dict", lambda f: floor_occupancy(furnished_room(), bounds={"x": 1}), r"^bounds: expected .* as real numbers, got objects"),
    ("occupancy exclude a string", lambda f: floor_occupancy(furnished_room(), exclude="floor"), r"^exclude: expected a list of geometry names, got str .*wrap it"),
    ("occupancy exclude a number", lambda f: floor_occupancy(furnished_room(), exclude=5), r"^exclude: expected a list of geometry names, got int"),
    ("occupancy exclude a dict", lambda f: floor_occupancy(furnished_room(), exclude={"floor": 1}), r"^exclude: expected a list of geometry names, got dict"),
    # Occupancy queries
    ("cell_of NaN", lambda f: _occ().cell_of([NAN, 0.0]), r"^xz: expected finite floor points"),
    ("is_free inf", lambda f: _occ().is_free([[INF, 0.0]]), r"^xz: expected finite floor points"),
    ("nearest_free NaN", lambda f: _occ().nearest_free([0.0, NAN]), r"^xz: expected finite floor points"),
    ("nearest_free a string", lambda f: _occ().nearest_free("ab"), r"^xz: expected floor points .* as real numbers, got text"),
    ("nearest_free several points", lambda f: _occ().nearest_free([[0, 0], [1, 1]]), r"^xz: expected one floor point"),
    # plan_chain: every argument
    ("plan_chain pelvis_height NaN (was NaN in the plan)", lambda f: _plan(pelvis_height=NAN), r"^pelvis_height: expected a finite number, got nan"),
    ("plan_chain pelvis_height inf", lambda f: _plan(pelvis_height=INF), r"^pelvis_height: expected a finite number, got inf"),
    ("plan_chain pelvis_height negative", lambda f: _plan(pelvis_height=-0.9), r"^pelvis_height: expected metres above the floor in \(0, 2\]"),
    ("plan_chain pelvis_height 1 km", lambda f: _plan(pelvis_height=1000.0), r"^pelvis_height: expected metres above the floor in \(0, 2\]"),
    ("plan_chain walk_text None (was None in the plan)", lambda f: _plan(walk_text=None), r"^walk_text: expected a caption .*got NoneType None"),
    ("plan_chain walk_text empty", lambda f: _plan(walk_text="  "), r"^walk_text: expected a caption"),
    ("plan_chain walk_text a list", lambda f: _plan(walk_text=["a person walks"]), r"^walk_text: expected a caption .*got list"),
    ("plan_chain interval_s 0.01 (ZeroDivisionError)", lambda f: _plan(interval_s=0.01), r"^interval_s: expected a whole number of frames at 20 fps .*got 0.01"),
    ("plan_chain interval_s 2.03 (was rounded)", lambda f: _plan(interval_s=2.03), r"^interval_s: expected a whole number of frames"),
    ("plan_chain interval_s NaN", lambda f: _plan(interval_s=NAN), r"^interval_s: expected a finite number, got nan"),
    ("plan_chain interval_s inf", lambda f: _plan(interval_s=INF), r"^interval_s: expected a finite number, got inf"),
    ("plan_chain interval_s 0", lambda f: _plan(interval_s=0), r"^interval_s: expected a whole number of frames"),
    ("plan_chain speed 1e-6 (ran for minutes)", lambda f: _plan(speed=1e-6), r"^speed: expected a walking speed from 0.1 to 10 m/s, got 1e-06"),
    ("plan_chain speed 1000", lambda f: _plan(speed=1000.0), r"^speed: expected a walking speed from 0.1 to 10 m/s"),
    ("plan_chain speed NaN", lambda f: _plan(speed=NAN), r"^speed: expected a finite number, got nan"),
    ("plan_chain speed inf", lambda f: _plan(speed=INF), r"^speed: expected a finite number, got inf"),
    ("plan_chain speed a string", lambda f: _plan(speed="1"), r"^speed: expected a finite number, got '1'"),
    ("plan_chain clearance negative (was read as 0)", lambda f: _plan(clearance=-0.1), r"^clearance: expected metres >= 0, got -0.1"),
    ("plan_chain clearance inf", lambda f: _plan(clearance=INF), r"^clearance: expected a finite number, got inf"),
    ("plan_chain max_frames NaN", lambda f: _plan(max_frames=NAN), r"^max_frames: expected an integer, got nan"),
    ("plan_chain max_frames 100.5", lambda f: _plan(max_frames=100.5), r"^max_frames: expected an integer, got 100.5"),
    ("plan_chain split_actions a string", lambda f: _plan(split_actions="no"), r"^split_actions: expected True or False, got 'no'"),
    ("plan_chain start_xz off the grid (said xz)", lambda f: _plan(start_xz=(30.0, 2.0)), r"^start_xz: expected a floor point on the grid \(x -4.10\.\.4.10"),
    ("plan_chain start_xz inf", lambda f: _plan(start_xz=(INF, 2.0)), r"^start_xz: expected a floor point \(x, z\) of two finite numbers"),
    ("plan_chain start_xz a string", lambda f: _plan(start_xz="3,2"), r"^start_xz: expected a floor point"),
    ("plan_chain start_xz None", lambda f: _plan(start_xz=None), r"^start_xz: expected a floor point \(x, z\) of two finite numbers, got None"),
    ("plan_chain start_xz three numbers", lambda f: _plan(start_xz=(3.0, 0.0, 2.0)), r"^start_xz: expected a floor point"),
    ("plan_chain start_xz in the sofa", lambda f: _plan(start_xz=(-2.4, -2.35)), r"^start_xz: \(-2.4, -2.35\) lies in cell .* which is blocked"),
    ("plan_chain action points a string (AttributeError)", lambda f: _plan(action_points="sit"), r"^action_points: expected a list of ActionPoint, got the string 'sit'"),
    ("plan_chain action points strings", lambda f: _plan(action_points=["sit", "wave"]), r"^action_points\[0\]: expected an ActionPoint, got str 'sit'"),
    ("plan_chain action points a dict", lambda f: _plan(action_points={"sit": _sit()}), r"^action_points: expected a list of ActionPoint, got dict"),
    ("plan_chain action points None", lambda f: _plan(action_points=None), r"^action_points: expected a list of ActionPoint, got NoneType"),
    ("plan_chain one ActionPoint unwrapped", lambda f: _plan(action_points=_sit()), r"^action_points: expected a list of ActionPoint, got one ActionPoint; wrap it"),
    ("plan_chain action points empty", lambda f: _plan(action_points=[]), r"^action_points: expected at least one ActionPoint"),
    ("plan_chain action point with None inside", lambda f: _plan(action_points=[_sit(), None]), r"^action_points\[1\]: expected an ActionPoint, got NoneType"),
    ("plan_chain action point text set to None later", lambda f: _plan_mutated(), r"^action_points\[0\]\.text: expected a caption"),
    ("plan_chain action point off the grid", lambda f: _plan(action_points=[_sit(position=(40.0, 0.5, 0.0))]),
     r"^action_points\[0\]\.position: expected a floor point on the grid"),
    ("plan_chain occupancy a scene", lambda f: plan_chain(furnished_room(), START, [_sit()]), r"^occupancy: expected an Occupancy"),
    # ActionPoint
    ("ActionPoint text None (was None in the plan)", lambda f: _sit(text=None), r"^text: expected a caption .*got NoneType None"),
    ("ActionPoint text empty", lambda f: _sit(text=""), r"^text: expected a caption"),
    ("ActionPoint text a number", lambda f: _sit(text=3), r"^text: expected a caption .*got int 3"),
    ("ActionPoint position inf", lambda f: _sit(position=(INF, 0.5, 0.0)), r"^position: expected three finite numbers"),
    ("ActionPoint position 1e300", lambda f: _sit(position=(1e300, 0.5, 0.0)), r"^position: expected three finite numbers"),
    ("ActionPoint position a string", lambda f: _sit(position="abc"), r"^position: expected three finite numbers .*got 'abc'"),
    ("ActionPoint position complex", lambda f: _sit(position=(1j, 0.5, 0.0)), r"^position: expected three finite numbers .* as real numbers, got complex"),
    ("ActionPoint position None", lambda f: _sit(position=None), r"^position: expected three finite numbers \(x, y, z\) in metres, got None"),
    ("ActionPoint frames True", lambda f: _sit(frames=True), r"^frames: expected a positive number of frames, got True"),
    ("ActionPoint frames 80.5", lambda f: _sit(frames=80.5), r"^frames: expected a positive number of frames, got 80.5"),
    ("ActionPoint hold True", lambda f: _sit(hold=True), r"^hold: expected 1 to frames = 80 frames, got True"),
    ("ActionPoint hold above frames", lambda f: _sit(hold=81), r"^hold: expected 1 to frames = 80 frames, got 81"),
    ("ActionPoint joint NaN", lambda f: _sit(joint=NAN), r"^joint: expected an integer"),
    # grids and paths
    ("astar NaN grid", lambda f: astar(np.full((4, 4), NAN), (0, 0), (3, 3)), r"^blocked: expected a 2-D boolean grid \(or of 0 and 1\)"),
    ("astar grid of strings", lambda f: astar(np.array([["a", "b"], ["c", "d"]]), (0, 0), (1, 1)), r"^blocked: expected a 2-D boolean grid"),
    ("segment_is_free NaN point", lambda f: segment_is_free(np.zeros((4, 4), bool), (NAN, 0.5), (2.5, 0.5)), r"^a: expected a point \(x, y\) of two finite numbers"),
    ("segment_is_free inf point", lambda f: segment_is_free(np.zeros((4, 4), bool), (0.5, 0.5), (INF, 0.5)), r"^b: expected a point"),
    ("smooth_path NaN cells", lambda f: smooth_path(np.zeros((4, 4), bool), [(0, 0), (NAN, 1), (3, 3)]), r"^cells: expected \(M >= 1, 2\) finite grid cells"),
    ("smooth_path cells a string", lambda f: smooth_path(np.zeros((4, 4), bool), "0011"), r"^cells: expected grid cells \(M, 2\) as real numbers, got text"),
    ("resample spacing NaN", lambda f: resample(np.array([[0.0, 0], [1, 0]]), NAN), r"^spacing: expected a finite number, got nan"),
    ("resample spacing inf", lambda f: resample(np.array([[0.0, 0], [1, 0]]), INF), r"^spacing: expected a finite number, got inf"),
    ("resample spacing 1e-12 (1e12 points)", lambda f: resample(np.array([[0.0, 0], [1, 0]]), 1e-12), r"^spacing: expected at most 1e7 points"),
    ("resample NaN polyline", lambda f: resample(np.array([[0.0, 0], [NAN, 0]]), 0.1), r"^polyline: expected \(M >= 1, D\) finite points"),
    ("path_length inf polyline", lambda f: path_length([[0.0, 0], [INF, 0]]), r"^polyline: expected \(M >= 1, D\) finite points"),
    ("to_canonical yaw NaN", lambda f: to_canonical(np.zeros((2, 3)), (0, 0), NAN), r"^yaw: expected a finite number, got nan"),
    ("to_scene origin inf", lambda f: to_scene(np.zeros((2, 3)), (INF, 0), 0.0), r"^origin_xz: expected a floor point \(x, z\) of two finite numbers"),
    ("to_scene points complex", lambda f: to_scene(np.zeros((2, 3), complex), (0, 0), 0.0), r"^points: expected .* as real numbers, got complex"),
    # chain (checked before the model is touched)
    ("chain plan None", lambda f: chain(None, None), r"^plan: expected a ChainPlan"),
    ("chain q 2.5", lambda f: chain(None, _plan(), q=2.5), r"^q: expected an integer, got 2.5"),
    ("chain j -1", lambda f: chain(None, _plan(), j=-1), r"^j: expected an integer >= 0, got -1"),
    ("chain config None", lambda f: chain(None, _plan(), config=None), r"^config: expected a RefineConfig, got NoneType"),
    ("chain transition_caption None", lambda f: chain(None, _plan(), transition_caption=None), r"^transition_caption: expected a caption"),
    # rooms
    ("random_room seed -1 (numpy's message)", lambda f: random_room(-1), r"^seed: expected an integer >= 0, got -1"),
    ("random_room seed 2.5", lambda f: random_room(2.5), r"^seed: expected an integer, got 2.5"),
    ("random_room seed a string", lambda f: random_room("1"), r"^seed: expected an integer, got '1'"),
    ("random_room n_objects -1", lambda f: random_room(0, n_objects=-1), r"^n_objects: expected an integer >= 0, got -1"),
    ("random_room n_objects a million", lambda f: random_room(0, n_objects=10 ** 6), r"^n_objects: expected at most 100 pieces"),
    ("random_room max_tries 1e9", lambda f: random_room(0, max_tries=10 ** 9), r"^max_tries: expected at most 100000 tries"),
    ("random_room size NaN", lambda f: random_room(0, size=(NAN, 6.0)), r"^size\[0\]: expected a finite number, got nan"),
    ("random_room size inf", lambda f: random_room(0, size=(8.0, INF)), r"^size\[1\]: expected a finite number, got inf"),
    ("random_room size negative", lambda f: random_room(0, size=(-8.0, 6.0)), r"^size\[0\]: expected metres in \(0, 10000\]"),
    ("random_room size a string", lambda f: random_room(0, size="86"), r"^size: expected \(width, depth\) in metres, got '86'"),
    ("random_room size None", lambda f: random_room(0, size=None), r"^size: expected \(width, depth\) in metres, got None"),
    ("random_room margin NaN", lambda f: random_room(0, margin=NAN), r"^margin: expected a finite number, got nan"),
    ("random_room margin negative", lambda f: random_room(0, margin=-1.0), r"^margin: expected metres in \[0, 10000\]"),
    ("room_shell width NaN", lambda f: room_shell(trimesh.Scene(), NAN, 4.0), r"^width: expected a finite number, got nan"),
    ("room_shell into a mesh", lambda f: room_shell(trimesh.creation.box(), 4.0, 4.0), r"^scene: expected a trimesh.Scene"),
    ("export_glb scene with an inf vertex", lambda f: export_glb(_room_with("shelf"), f.tmp / "r.glb"), r"^scene: geometry 'shelf': expected finite"),
    ("export_glb root_path NaN", lambda f: export_glb(furnished_room(), f.tmp / "r.glb", root_path=[[0, 0, 0], [NAN, 0, 0]]), r"^root_path: contains NaN"),
    ("export_glb root_path 1e200", lambda f: export_glb(furnished_room(), f.tmp / "r.glb", root_path=[[0, 0, 0], [1e200, 0, 0]]), r"^root_path: expected positions in metres within"),
    ("export_glb root_path (M, 2)", lambda f: export_glb(furnished_room(), f.tmp / "r.glb", root_path=[[0, 0], [1, 1]]), r"^root_path: expected \(M >= 1, 3\)"),
    ("export_glb root_path complex", lambda f: export_glb(furnished_room(), f.tmp / "r.glb", root_path=np.ones((2, 3), complex)), r"^root_path: .* got complex"),
    ("export_glb radius NaN", lambda f: export_glb(furnished_room(), f.tmp / "r.glb", radius=NAN), r"^radius: expected a finite number, got nan"),
    ("export_glb radius 10 m", lambda f: export_glb(furnished_room(), f.tmp / "r.glb", radius=10.0), r"^radius: expected metres in \(0, 1\]"),
    ("export_glb onto a folder", lambda f: export_glb(furnished_room(), f.folder("room.glb")), r"^path: expected a file name ending in \.glb, got .* which is a folder"),
    ("export_glb not .glb", lambda f: export_glb(furnished_room(), f.tmp / "room.obj"), r"^path: expected a file name ending in \.glb"),
    # the reader: values that overflow once normalised, and bad arguments
    ("reader Std.npy 1e-45", lambda f: _read(f.tmp, _set_stat("Std.npy", 5, 1e-45)),
     r"new_joint_vecs/\d+\.npy: expected features that stay finite once normalised with .*Mean\.npy and .*Std\.npy, got infinite values: channel 5"),
    ("reader Mean.npy 1e38", lambda f: _read(f.tmp, _set_stat("Mean.npy", 7, 1e38)), r"\.npy: expected features that stay finite once normalised .* channel 7"),
    ("reader a feature 3e38", lambda f: _read(f.tmp, _set_feature(3e38)), r"new_joint_vecs/\d+\.npy: expected features that stay finite once normalised .* channel 5, feature 3e\+38"),
    ("reader a float64 feature 1e300", lambda f: _read(f.tmp, _set_feature(1e300, np.float64)), r"\.npy: expected features that stay finite once normalised .* channel 5"),
    ("reader 1e300 without normalising", lambda f: _read(f.tmp, _set_feature(1e300, np.float64), normalize=False),
     r"new_joint_vecs/\d+\.npy: expected float32 features, got channel 5 = 1e\+300"),
    ("reader end 1e308 (OverflowError)", lambda f: _read(f.tmp, _text("a#a/DET#0#1e308")), r"texts/\d+\.txt:1: start/end: expected seconds >= 0 and at most 1000000 .*'1e308'"),
    ("reader start 1e308", lambda f: _read(f.tmp, _text("a#a/DET#1e308#0")), r"texts/\d+\.txt:1: start/end: expected seconds >= 0 and at most 1000000"),
    ("reader end 1e7", lambda f: _read(f.tmp, _text("a#a/DET#0#1e7")), r"texts/\d+\.txt:1: start/end: expected seconds"),
    ("reader seed 2.5 (numpy's message)", lambda f: HumanML3D(stub_path(), "val", seed=2.5), r"^seed: expected an integer, got 2.5"),
    ("reader seed -1", lambda f: HumanML3D(stub_path(), "val", seed=-1), r"^seed: expected an integer >= 0, got -1"),
    ("reader seed a string", lambda f: HumanML3D(stub_path(), "val", seed="0"), r"^seed: expected an integer, got '0'"),
    ("reader normalize a string", lambda f: HumanML3D(stub_path(), "val", normalize="no"), r"^normalize: expected True or False, got 'no'"),
    ("reader random_crop None", lambda f: HumanML3D(stub_path(), "val", random_crop=None), r"^random_crop: expected True or False, got None"),
    ("reader root None", lambda f: HumanML3D(None, "val"), r"^root: expected a HumanML3D folder \(a path\), got NoneType"),
    ("reader set_epoch 1.5", lambda f: HumanML3D(stub_path(), "val").set_epoch(1.5), r"^epoch: expected an integer, got 1.5"),
    # synthetic data
    ("generate_motion seed -1", lambda f: generate_motion(-1, 0), r"^seed: expected an integer >= 0, got -1"),
    ("generate_motion index 2.5", lambda f: generate_motion(0, 2.5), r"^index: expected an integer, got 2.5"),
    ("generate_motion chain_probability NaN", lambda f: generate_motion(0, 0, chain_probability=NAN), r"^chain_probability: expected a finite number"),
    ("generate_motion chain_probability 2", lambda f: generate_motion(0, 0, chain_probability=2.0), r"^chain_probability: expected a probability from 0 to 1"),
    ("generate_motion program a list", lambda f: generate_motion(0, 0, program=["walk"]), r"^program: expected one of .* or None, got list"),
    ("generate_dataset num_motions 2.5", lambda f: generate_dataset(2.5, progress=False), r"^num_motions: expected an integer, got 2.5"),
    ("generate_dataset start -1", lambda f: generate_dataset(1, start=-1, progress=False), r"^start: expected an integer >= 0"),
    ("split_names fractions NaN", lambda f: split_names(["a", "b"], [NAN, 0.5, 0.5], 0), r"^split_fractions: expected three non-negative numbers summing to 1"),
    ("split_names fractions inf", lambda f: split_names(["a", "b"], [INF, 0, 0], 0), r"^split_fractions: expected three"),
    ("split_names fractions a string", lambda f: split_names(["a", "b"], "0.8,0.1,0.1", 0), r"^split_fractions: expected three .*got '0.8,0.1,0.1'"),
    ("build_dataset fractions NaN, before any work", lambda f: build_dataset(f.tmp / "never", 2, split_fractions=(NAN, 0.5, 0.5), progress=False),
     r"^split_fractions: expected three"),
    ("build_dataset mirror a string", lambda f: build_dataset(f.tmp / "never", 2, mirror="yes", progress=False), r"^mirror: expected True or False, got 'yes'"),
    # export: BVH and glTF
    ("to_bvh complex joints (imaginary part dropped)", lambda f: export.to_bvh(_joints(dtype=complex) + 1j),
     r"^joints: expected global positions .* as real numbers, got complex numbers"),
    ("to_bvh complex torch tensor", lambda f: export.to_bvh(torch.as_tensor(_joints(), dtype=torch.complex64)), r"^joints: .* got complex numbers"),
    ("to_bvh bool joints", lambda f: export.to_bvh(_joints() > 0), r"^joints: .* got booleans"),
    ("to_bvh joints a string", lambda f: export.to_bvh("joints.npy"), r"^joints: .* got text"),
    ("to_bvh joints with None", lambda f: export.to_bvh([[[0, 0, None]] * 22]), r"^joints: .* got objects"),
    ("to_bvh joints None", lambda f: export.to_bvh(None), r"^joints: expected global positions .* got None"),
    ("to_bvh joints 1e200 m (LinAlgError)", lambda f: export.to_bvh(_joints(1e200)), r"^joints: expected positions in metres within 10000 m .*1\.\d+e\+200"),
    ("to_bvh joints in millimetres of a long walk", lambda f: export.to_bvh(_joints() * 1000 + 20000), r"^joints: expected positions in metres within 10000 m"),
    ("to_bvh joints inf", lambda f: export.to_bvh(_joints(INF)), r"^joints: contains NaN or infinite values"),
    ("to_bvh scale NaN", lambda f: export.to_bvh(_joints(), scale=NAN), r"^scale: expected a positive number \(file units per metre\)"),
    ("to_bvh scale inf", lambda f: export.to_bvh(_joints(), scale=INF), r"^scale: expected a positive number .* at most 1e\+06, got inf"),
    ("to_bvh scale 1e300", lambda f: export.to_bvh(_joints(), scale=1e300), r"^scale: expected a positive number .* at most 1e\+06"),
    ("to_bvh scale True", lambda f: export.to_bvh(_joints(), scale=True), r"^scale: expected a positive number .* got True"),
    ("to_bvh scale a string", lambda f: export.to_bvh(_joints(), scale="100"), r"^scale: expected a positive number .* got '100'"),
    ("to_bvh fps a billion (Frame Time 0.00000000)", lambda f: export.to_bvh(_joints(), fps=10 ** 9), r"^fps: expected at most 1000 frames per second"),
    ("to_bvh fps NaN", lambda f: export.to_bvh(_joints(), fps=NAN), r"^fps: expected an integer, got nan"),
    ("save_bvh onto a folder (IsADirectoryError)", lambda f: export.save_bvh(_joints(), f.folder("clip.bvh")), r"^path: expected a file name ending in \.bvh, got .* which is a folder"),
    ("save_bvh under a file", lambda f: export.save_bvh(_joints(), f.file("mine.txt") / "clip.bvh"), r"^path: expected a file in a folder, got .* whose parent .*mine\.txt' is a file"),
    ("save_bvh path None", lambda f: export.save_bvh(_joints(), None), r"^path: expected a file name ending in \.bvh, got NoneType"),
    ("save_bvh joints 1e200", lambda f: export.save_bvh(_joints(1e200), f.tmp / "big.bvh"), r"^joints: expected positions in metres within"),
    ("save_glb onto a folder", lambda f: export.save_glb(_joints(), f.folder("clip.glb")), r"^path: expected a file name ending in \.glb, got .* which is a folder"),
    ("save_glb complex joints", lambda f: export.save_glb(_joints(dtype=complex), f.tmp / "c.glb"), r"^joints: .* got complex numbers"),
    ("save_glb fps a million", lambda f: export.save_glb(_joints(), f.tmp / "c.glb", fps=10 ** 6), r"^fps: expected at most 1000"),
    ("global_rotations complex", lambda f: export.global_rotations(_joints(dtype=complex)), r"^joints: .* got complex numbers"),
    # figures and videos: hints, joints, knobs
    ("gif NaN hint on the mask (drawn silently)", lambda f: save_animation(_joints(), f.tmp / "a.gif", hints=_hints(NAN)),
     r"^hints\.positions: expected finite metres, got NaN or infinite values at 1 entries, the first at frame 3, joint 0 \(pelvis\), on the mask"),
    ("gif NaN hint off the mask", lambda f: save_animation(_joints(), f.tmp / "a.gif", hints=_hints(NAN, on_mask=False)), r"^hints\.positions: .* off the mask"),
    ("gif inf hint", lambda f: save_animation(_joints(), f.tmp / "a.gif", hints=_hints(INF, joint=20)), r"^hints\.positions: .* joint 20 \(left_wrist\)"),
    ("gif hint 1e200 m", lambda f: save_animation(_joints(), f.tmp / "a.gif", hints=_hints(1e200)), r"^hints\.positions: expected positions in metres within"),
    ("gif hint complex", lambda f: save_animation(_joints(), f.tmp / "a.gif", hints=(_hints()[0].astype(complex), _hints()[1])), r"^hints\.positions: .* got complex"),
    ("gif hint mask of 0.5", lambda f: save_animation(_joints(), f.tmp / "a.gif", hints=(_hints()[0], np.full((8, 22), 0.5))), r"^hints\.mask: expected booleans \(or 0 and 1\)"),
    ("gif hints a string", lambda f: save_animation(_joints(), f.tmp / "a.gif", hints="hint"), r"^hints: expected \(positions \(8, 22, 3\), mask \(8, 22\)\) or a Hint, got str"),
    ("gif hints a dict", lambda f: save_animation(_joints(), f.tmp / "a.gif", hints={"positions": 1, "mask": 2}), r"^hints: expected .* or a Hint, got dict"),
    ("gif hints a Hint of two motions", lambda f: save_animation(_joints(), f.tmp / "a.gif", hints=Hint(torch.zeros(2, 8, 22, 3), torch.zeros(2, 8, 22, dtype=torch.bool))),
     r"^hints: expected one motion's hint .* got a Hint of 2 motions"),
    ("gif joints complex", lambda f: save_animation(_joints(dtype=complex), f.tmp / "a.gif"), r"^joints: expected global joints .* got complex"),
    ("gif joints 1e200", lambda f: save_animation(_joints(1e200), f.tmp / "a.gif"), r"^joints: expected positions in metres within"),
    ("gif fps 1000", lambda f: save_animation(_joints(), f.tmp / "a.gif", fps=1000), r"^fps: expected at most 100 frames per second"),
    ("gif size NaN", lambda f: save_animation(_joints(), f.tmp / "a.gif", size=NAN), r"^size: expected a finite number, got nan"),
    ("gif size 1e6 inches", lambda f: save_animation(_joints(), f.tmp / "a.gif", size=1e6), r"^size: expected inches > 0 with size \* dpi at most 4096 pixels"),
    ("gif dpi 0", lambda f: save_animation(_joints(), f.tmp / "a.gif", dpi=0), r"^dpi: expected an integer >= 1, got 0"),
    ("gif elev NaN", lambda f: save_animation(_joints(), f.tmp / "a.gif", elev=NAN), r"^elev: expected a finite number, got nan"),
    ("gif azim inf", lambda f: save_animation(_joints(), f.tmp / "a.gif", azim=INF), r"^azim: expected a finite number, got inf"),
    ("gif onto a folder", lambda f: save_animation(_joints(), f.folder("walk.gif")), r"^path: expected a file name ending in \.gif or \.mp4, got .* which is a folder"),
    ("frame strip NaN hint", lambda f: plot_frame_strip(_joints(), hints=_hints(NAN)), r"^hints\.positions: expected finite metres"),
    ("frame strip frames out of range", lambda f: plot_frame_strip(_joints(), frames=[0, 99]), r"^frames: expected a list of frame indices 0\.\.7"),
    ("frame strip frames NaN", lambda f: plot_frame_strip(_joints(), frames=[0, NAN]), r"^frames: expected a list of frame indices"),
    ("frame strip n 0", lambda f: plot_frame_strip(_joints(), n=0), r"^n: expected an integer >= 1"),
    ("frame strip joints NaN", lambda f: plot_frame_strip(_joints(NAN)), r"^joints: contains NaN or infinite"),
    ("trajectory inf hint", lambda f: plot_trajectory(_joints(), hints=_hints(INF)), r"^hints\.positions: expected finite metres"),
    ("trajectory joints_to_plot a string", lambda f: plot_trajectory(_joints(), joints_to_plot="0"), r"^joints_to_plot: expected joint indices 0\.\.21"),
    ("trajectory joints complex", lambda f: plot_trajectory(_joints(dtype=complex)), r"^joints: expected global joints .* got complex"),
]


@pytest.fixture(scope="module")
def f(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuzz")
    counter = iter(range(10 ** 6))

    def folder(name):
        p = tmp / f"f{next(counter)}" / name
        p.mkdir(parents=True)
        return p

    def file(name):
        p = tmp / f"f{next(counter)}" / name
        p.parent.mkdir(parents=True)
        p.write_text("mine\n")
        return p
    return SimpleNamespace(tmp=tmp, folder=folder, file=file)


@pytest.mark.parametrize("call, message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_hostile_input_gives_a_clear_error(call, message, f):
    def written():
        return sorted(p for p in f.tmp.rglob("*") if p.is_file() and p.suffix in (".bvh", ".glb", ".gif"))
    before = written()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ValueError, match=message):
            call(f)
    assert written() == before, "a refused call wrote a file"
    assert not (f.tmp / "never").exists()


def test_refused_writes_leave_the_target_alone(f):
    folder = f.folder("clip.bvh")
    (folder / "inside.txt").write_text("mine\n")
    with pytest.raises(ValueError):
        export.save_bvh(_joints(), folder)
    assert (folder / "inside.txt").read_text() == "mine\n" and sorted(p.name for p in folder.parent.iterdir()) == ["clip.bvh"]
    victim = f.file("walk.bvh")
    with pytest.raises(ValueError):
        export.save_bvh(_joints(1e200), victim)
    assert victim.read_text() == "mine\n"


# ------------------------------------------------------------------------------------------ documented correct results
def test_exclude_none_blocks_nothing_more_on_the_default_room():
    # the floor slab lies below step_height, so excluding nothing gives the same grid
    assert np.array_equal(floor_occupancy(furnished_room(), exclude=None).blocked, _occ().blocked)


def test_body_radius_zero_is_the_raw_footprint():
    occ = floor_occupancy(furnished_room(), body_radius=0)
    assert np.array_equal(occ.blocked, occ.footprint_cells) and occ.blocked.sum() < _occ().blocked.sum()


def test_finite_scene_keeps_its_furniture_where_an_inf_vertex_freed_cells():
    occ = floor_occupancy(furnished_room(), bounds=((-4, -3), (4, 3)))
    shelf = occ.is_free(np.array([[-3.75, 1.2]]))
    assert not shelf.any()   # the shelf's cells are blocked (an inf vertex once freed them)


def test_plan_accepts_numpy_and_torch_forms():
    a = _plan(start_xz=torch.tensor([3.0, 2.0]), action_points=(_sit(frames=np.int64(80)),), speed=np.float32(1.0))
    b = _plan()
    assert [s.caption for s in a.segments] == [s.caption for s in b.segments]
    assert all(np.array_equal(x.positions, y.positions) for x, y in zip(a.segments, b.segments))
    assert isinstance(a.segments[-1].action.frames, int)


def test_interval_of_whole_frames_spaces_the_keyframes():
    plan = _plan(interval_s=1.5)  # 30 frames
    walk = plan.segments[0]
    assert {0, 30, 60, 90} <= set(walk.keyframes) and 40 not in walk.keyframes   # and the path's corners
    assert np.isfinite(walk.positions).all()
    assert all(isinstance(s.caption, str) and s.caption for s in plan.segments)


def test_resample_of_one_point_is_that_point():
    np.testing.assert_array_equal(resample(np.array([[1.0, 2.0]]), 0.5), [[1.0, 2.0]])


def test_random_room_takes_numpy_ints():
    a, b = random_room(np.int64(3)), random_room(3)
    assert sorted(a.geometry) == sorted(b.geometry)
    np.testing.assert_allclose(a.bounds, b.bounds)


def test_end_beyond_the_clip_cuts_to_its_end(tmp_path):
    """HumanML3D's rule: motion[int(start * 20):int(end * 20)], so an end past the clip keeps the rest of it."""
    root = _dataset(tmp_path, _text("a person hops#a/DET#0#1e5"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = HumanML3D(root, "val", random_crop=False)
    first = (root / "val.txt").read_text().split()[0]
    names = [e.name for e in ds.entries]
    assert f"{first}_0" in names and first not in names
    entry = ds.entries[names.index(f"{first}_0")]
    assert len(entry.features) == len(np.load(root / "new_joint_vecs" / f"{first}.npy"))


def test_reader_seed_as_integral_float_gives_the_same_items():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = HumanML3D(stub_path(), "val", seed=3.0), HumanML3D(stub_path(), "val", seed=3)
    assert a.seed == 3 and torch.equal(a[0]["motion"], b[0]["motion"]) and torch.isfinite(a[0]["motion"]).all()


def test_reader_refuses_statistics_changed_after_loading():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = HumanML3D(stub_path(), "val")
    ds.normalizer.std = ds.normalizer.std.copy()
    ds.normalizer.std[9] = 1e-45
    with pytest.raises(ValueError, match=r"new_joint_vecs/\d+\.npy: expected features that stay finite .* channel 9"):
        ds[0]


def test_bvh_of_a_grad_tensor_and_of_millimetres():
    j = _joints()
    t = torch.tensor(j, requires_grad=True)
    assert export.to_bvh(t) == export.to_bvh(j)
    cm, mm = export.to_bvh(j), export.to_bvh(j, scale=1000)
    first = lambda text: np.array(text.split("Frame Time:")[1].splitlines()[1].split()[:3], dtype=float)
    np.testing.assert_allclose(first(mm), first(cm) * 10, rtol=1e-6)


def test_gif_takes_a_hint_of_one_motion(f):
    pos, mask = _hints(frame=1)
    hint = Hint(torch.as_tensor(pos, dtype=torch.float32)[None], torch.as_tensor(mask)[None])
    path = save_animation(_joints()[:3], f.tmp / "hint.gif", hints=Hint(hint.positions[:, :3], hint.mask[:, :3]), size=1, dpi=20)
    assert path.is_file() and path.stat().st_size > 0
