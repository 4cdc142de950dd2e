"""A scene: its floor plan (when procedural), navigation graph and mesh, cached on disk."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import trimesh

from . import cache
from .families import Family
from .floorplan import AGENT_RADIUS, FloorPlan, generate_floor_plan, scene_rng
from .mesh import build_mesh
from .navgraph import NavGraph, largest_component, lattice_edges


@dataclass(eq=False)
class Scene:
    """Everything about one scene that does not depend on the sound or the episode.

    ``plan`` and ``mesh`` exist for procedural scenes; scenes read from SoundSpaces data only
    have their graph (their meshes are not part of the SoundSpaces download).
    """

    scene_id: str
    graph: NavGraph
    plan: FloorPlan | None = None
    _mesh: trimesh.Trimesh | None = field(default=None, repr=False)
    _mesh_seed: tuple[str, int] | None = field(default=None, repr=False)

    @property
    def mesh(self) -> trimesh.Trimesh | None:
        if self._mesh is None and self.plan is not None:
            self._mesh = _load_or_build_mesh(self)
        return self._mesh

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) in metres of what a top-down map should show."""
        if self.plan is not None:
            return (0.0, 0.0, self.plan.width, self.plan.depth)
        p = self.graph.positions
        g = self.graph.grid
        return (p[:, 0].min() - g, p[:, 1].min() - g, p[:, 0].max() + g, p[:, 1].max() + g)


def graph_from_plan(plan: FloorPlan) -> NavGraph:
    """The lattice of a plan, reduced to its largest connected component.

    Keeping one component (SoundSpaces drops components under 10 nodes) means every goal is
    reachable from every start; the generator already refuses furniture that would cut a part off.
    """
    ij, edges = lattice_edges(plan.cells >= 0, plan.grid, plan.obstacle_rects(), AGENT_RADIUS)
    keep = largest_component(len(ij), edges)
    new_index = -np.ones(len(ij), dtype=np.int64)
    new_index[keep] = np.arange(keep.sum())
    edges = new_index[edges]
    edges = edges[(edges >= 0).all(axis=1)]
    positions = (ij[keep] + 0.5) * plan.grid
    return NavGraph.from_edges(plan.grid, positions, edges)


def load_scene(family: Family, index: int) -> Scene:
    """Scene ``index`` of ``family``, from the disk cache or generated (and then cached)."""
    scene_id = family.scene_id(index)
    d = cache.scene_dir(scene_id)
    plan_file, graph_file = d / "plan.json", d / "graph.npz"
    if plan_file.exists() and graph_file.exists():
        plan = FloorPlan.from_dict(json.loads(plan_file.read_text()))
        with np.load(graph_file) as z:
            graph = NavGraph(plan.grid, z["positions"], z["neighbors"])
    else:
        plan = generate_floor_plan(family, index)
        graph = graph_from_plan(plan)
        cache.save_json(plan_file, plan.to_dict())
        cache.save_npz(graph_file, positions=graph.positions, neighbors=graph.neighbors)
    return Scene(scene_id, graph, plan, _mesh_seed=(family.name, index))


def _load_or_build_mesh(scene: Scene) -> trimesh.Trimesh:
    path = cache.scene_dir(scene.scene_id) / "mesh.npz"
    if path.exists():
        with np.load(path) as z:
            mesh = trimesh.Trimesh(
                z["vertices"], z["faces"], face_colors=z["colors"], process=False
            )
            mesh.face_attributes["material"] = z["material"]
            mesh.face_attributes["room"] = z["room"]
        return mesh
    family, index = scene._mesh_seed
    mesh = build_mesh(scene.plan, scene_rng(family, index, "mesh"))
    cache.save_npz(
        path,
        vertices=mesh.vertices,
        faces=mesh.faces,
        colors=mesh.visual.face_colors,
        material=mesh.face_attributes["material"],
        room=mesh.face_attributes["room"],
    )
    return mesh
