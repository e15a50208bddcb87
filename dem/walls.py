"""Triangle-mesh walls in frame M: topology for face/edge/vertex contact, per-face accumulators.

A wall is a closed triangle mesh given in its body frame M (docs/conventions.md), normals
into the powder, moving rigidly with M's pose (p, q) and twist (v, omega).  Each wall has its
own sliding friction ``mu`` (particle-wall), so a drum cell's wall differs from the mould's.

Contact features without double counting (dem.kernels): the closest point of each nearby
triangle is classified as face interior, edge or vertex.  A face contact always counts; an
edge contact is reported only by the edge's owner triangle (lowest index) and only if the
other triangle's closest point is on that same edge; a vertex contact only by its owner and
only if every triangle at the vertex has its closest point at that vertex.  So a sphere over
a convex edge or vertex gets one contact, and a sphere over a face gets exactly that face.
Impulse and contact time of an edge/vertex contact go to the owner triangle.
"""
from __future__ import annotations

import numpy as np
import trimesh

from robomould.dem.errors import DemInputError
from robomould.dem.geometry import check_container

__all__ = ["MeshWall", "pack_walls"]


class MeshWall:
    """One rigid wall: ``MeshWall(mesh, mu, name)``.

    mesh: trimesh.Trimesh in frame M (m), checked as a container unless ``check=False``.
    mu: particle-wall sliding friction (>= 0); None takes DemParams.mu_pw when the
    simulation is built.  After a run: ``face_impulse`` (nf,) N s, compressive normal
    impulse integral F_n dt per face; ``face_contact_time`` (nf,) s, time with at least one
    compressive contact; ``wrench_end``/``wrench_mean`` (6,) force and torque the particles
    exert on this wall about M's origin, world axes.
    """

    def __init__(self, mesh: trimesh.Trimesh, mu: float | None = None, name: str = "wall", check: bool = True):
        if not isinstance(mesh, trimesh.Trimesh):
            raise DemInputError(f"wall {name!r}: mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
        if mu is not None and (not np.isfinite(mu) or mu < 0):
            raise DemInputError(f"wall {name!r}: mu = {mu!r}: friction must be in [0, inf)")
        if check:
            check_container(mesh, f"wall {name!r}")
        self.name = name
        self.mu = None if mu is None else float(mu)
        self.vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        self.normals = np.ascontiguousarray(mesh.face_normals, dtype=np.float64)
        self.areas = np.asarray(mesh.area_faces, dtype=np.float64)
        self.centroids = np.asarray(mesh.triangles_center, dtype=np.float64)
        self.mesh = mesh
        # topology: edges (v0v1, v1v2, v2v0 per face) and their faces
        fe = np.asarray(mesh.faces_unique_edges, dtype=np.int64)
        ne = len(mesh.edges_unique)
        edge_tris = -np.ones((ne, 2), dtype=np.int64)
        cnt = np.zeros(ne, dtype=np.int64)
        for t in range(len(self.faces)):
            for k in range(3):
                e = fe[t, k]
                if cnt[e] < 2:
                    edge_tris[e, cnt[e]] = t
                cnt[e] += 1
        self.tri_edges = fe
        self.edge_tris = edge_tris
        self._sim = None
        self._offset = 0

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    def _acc(self, name):
        if self._sim is None:
            return np.zeros(self.n_faces)
        arr = getattr(self._sim.state, name)
        return arr[self._offset:self._offset + self.n_faces].copy()

    @property
    def face_impulse(self) -> np.ndarray:
        return self._acc("face_impulse")

    @property
    def face_contact_time(self) -> np.ndarray:
        return self._acc("face_contact_time")

    @property
    def wrench_end(self) -> np.ndarray:
        return np.zeros(6) if self._sim is None else self._sim.wall_wrench_end[self._sim.walls.index(self)].copy()

    @property
    def wrench_mean(self) -> np.ndarray:
        return np.zeros(6) if self._sim is None else self._sim.wall_wrench_mean[self._sim.walls.index(self)].copy()


def pack_walls(walls, mu_default: float):
    """Flatten walls into the kernels' arrays (global triangle/vertex/edge numbering)."""
    verts, tri_v, tri_wall, tri_mu, tri_n, tri_edges, edge_tris = [], [], [], [], [], [], []
    voff = toff = eoff = 0
    for w_i, w in enumerate(walls):
        w._offset = toff
        verts.append(w.vertices)
        tri_v.append(w.faces + voff)
        tri_wall.append(np.full(w.n_faces, w_i, dtype=np.int64))
        tri_mu.append(np.full(w.n_faces, mu_default if w.mu is None else w.mu))
        tri_n.append(w.normals)
        tri_edges.append(w.tri_edges + eoff)
        et = w.edge_tris.copy()
        et[et >= 0] += toff
        edge_tris.append(et)
        voff += len(w.vertices)
        toff += w.n_faces
        eoff += len(w.edge_tris)
    if not walls:
        z3 = np.zeros((0, 3))
        zi = np.zeros((0, 3), dtype=np.int64)
        return dict(verts=z3, tri_v=zi, tri_wall=np.zeros(0, np.int64), tri_mu=np.zeros(0), tri_n=z3,
                    tri_edges=zi, edge_tris=np.zeros((0, 2), np.int64), edge_owner=np.zeros(0, np.int64),
                    vert_owner=np.zeros(0, np.int64), vt_start=np.zeros(1, np.int64),
                    vt_idx=np.zeros(0, np.int64))
    verts = np.ascontiguousarray(np.concatenate(verts))
    tri_v = np.ascontiguousarray(np.concatenate(tri_v))
    edge_tris = np.ascontiguousarray(np.concatenate(edge_tris))
    edge_owner = np.where(edge_tris[:, 1] >= 0, np.minimum(edge_tris[:, 0], np.where(edge_tris[:, 1] >= 0,
                          edge_tris[:, 1], edge_tris[:, 0])), edge_tris[:, 0])
    nv = len(verts)
    flat = tri_v.ravel()
    tri_of = np.repeat(np.arange(len(tri_v)), 3)
    order = np.lexsort((tri_of, flat))
    vt_idx = tri_of[order]
    vt_start = np.zeros(nv + 1, dtype=np.int64)
    np.add.at(vt_start, flat + 1, 1)
    vt_start = np.cumsum(vt_start)
    vert_owner = np.full(nv, -1, dtype=np.int64)
    has = vt_start[1:] > vt_start[:-1]
    vert_owner[has] = vt_idx[vt_start[:-1][has]]
    return dict(verts=verts, tri_v=tri_v, tri_wall=np.concatenate(tri_wall), tri_mu=np.concatenate(tri_mu),
                tri_n=np.ascontiguousarray(np.concatenate(tri_n)), tri_edges=np.concatenate(tri_edges),
                edge_tris=edge_tris, edge_owner=edge_owner.astype(np.int64), vert_owner=vert_owner,
                vt_start=vt_start, vt_idx=vt_idx.astype(np.int64))
