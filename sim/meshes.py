"""Tiny mesh generators for the procedural object families, written as OBJ files.

pybullet renders OBJ meshes with per-vertex normals in both renderers (its EGL plugin could not
take meshes given as vertex lists), so every generated part is cached as an OBJ file keyed by the
hash of its geometry.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass

import numpy as np


@dataclass
class Mesh:
    vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3) int, counter-clockwise seen from outside

    def transformed(self, R=None, t=None) -> "Mesh":
        v = self.vertices
        if R is not None:
            v = v @ np.asarray(R).T
        if t is not None:
            v = v + np.asarray(t)
        return Mesh(v, self.faces)


def lathe(profile, segments: int = 32) -> Mesh:
    """Surface of revolution about z. ``profile`` is a list of (radius, z) from one end to the
    other; a radius of 0 closes the surface at that end. Faces point outward when the profile runs
    bottom to top on the outside (and back down on the inside for shells)."""
    prof = np.asarray(profile, float)
    ang = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    verts, rings = [], []
    for r, z in prof:
        if r <= 1e-9:
            rings.append([len(verts)])
            verts.append([0.0, 0.0, z])
        else:
            rings.append(list(range(len(verts), len(verts) + segments)))
            verts.extend([[r * np.cos(a), r * np.sin(a), z] for a in ang])
    faces = []
    for a, b in zip(rings[:-1], rings[1:]):
        if len(a) == 1 and len(b) == 1:
            continue
        for i in range(segments):
            j = (i + 1) % segments
            if len(a) == 1:
                faces.append([a[0], b[j], b[i]][::-1])
            elif len(b) == 1:
                faces.append([a[i], a[j], b[0]])
            else:
                faces.append([a[i], a[j], b[j]])
                faces.append([a[i], b[j], b[i]])
    return Mesh(np.asarray(verts), np.asarray(faces, int))


def box(size) -> Mesh:
    """Axis-aligned box centred at the origin, 4 vertices per face (flat normals)."""
    sx, sy, sz = np.asarray(size, float) / 2
    verts, faces = [], []
    for axis in range(3):
        for sign in (-1, 1):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1
            w = np.cross(n, u)
            half = np.array([sx, sy, sz])
            c = n * half[axis]
            du, dw = u * half[(axis + 1) % 3], w * half[(axis + 2) % 3] * np.sign(w.sum())
            quad = [c - du - dw, c + du - dw, c + du + dw, c - du + dw]
            base = len(verts)
            verts.extend(quad)
            f1, f2 = [base, base + 1, base + 2], [base, base + 2, base + 3]
            if np.dot(np.cross(quad[1] - quad[0], quad[2] - quad[0]), n) < 0:
                f1, f2 = f1[::-1], f2[::-1]
            faces.extend([f1, f2])
    return Mesh(np.asarray(verts), np.asarray(faces, int))


def tube(path, radii, segments: int = 16) -> Mesh:
    """A closed tube of varying radius along a 3D polyline (end caps included)."""
    path = np.asarray(path, float)
    radii = np.broadcast_to(np.asarray(radii, float), (len(path),))
    tang = np.gradient(path, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    ref = np.array([0.0, 0.0, 1.0]) if abs(tang[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    ang = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    verts, faces = [], []
    for p, t, r in zip(path, tang, radii):
        n1 = np.cross(t, ref)
        n1 /= np.linalg.norm(n1)
        n2 = np.cross(t, n1)
        verts.extend([p + r * (np.cos(a) * n1 + np.sin(a) * n2) for a in ang])
    m = len(path)
    for k in range(m - 1):
        for i in range(segments):
            j = (i + 1) % segments
            a, b, c, d = k * segments + i, k * segments + j, (k + 1) * segments + j, (k + 1) * segments + i
            faces.extend([[a, c, b], [a, d, c]])
    c0, c1 = len(verts), len(verts) + 1
    verts.extend([path[0], path[-1]])
    for i in range(segments):
        j = (i + 1) % segments
        faces.append([c0, i, j])
        faces.append([c1, (m - 1) * segments + j, (m - 1) * segments + i])
    mesh = Mesh(np.asarray(verts), np.asarray(faces, int))
    return _orient_outward(mesh)


def _orient_outward(mesh: Mesh) -> Mesh:
    """Flip all faces when the mesh's signed volume is negative (inside-out)."""
    v, f = mesh.vertices, mesh.faces
    vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum()
    return Mesh(v, f[:, ::-1].copy()) if vol < 0 else mesh


def vertex_normals(mesh: Mesh) -> np.ndarray:
    v, f = mesh.vertices, mesh.faces
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)


def mesh_cache_dir() -> str:
    d = os.environ.get("GAZETEACH_MESH_CACHE") or os.path.join(tempfile.gettempdir(), "gazeteach-meshes")
    os.makedirs(d, exist_ok=True)
    return d


def write_obj(mesh: Mesh) -> str:
    """Write (once) and return the path of an OBJ file holding the mesh, with normals."""
    if not np.all(np.isfinite(mesh.vertices)):
        # pybullet crashes (segfault) on a mesh with NaN vertices; fail here, in Python
        raise ValueError("mesh has non-finite vertices; the object generator produced NaN")
    v = np.round(mesh.vertices, 6)
    key = hashlib.sha1(v.tobytes() + mesh.faces.astype(np.int64).tobytes()).hexdigest()[:16]
    path = os.path.join(mesh_cache_dir(), f"{key}.obj")
    if os.path.exists(path):
        return path
    n = vertex_normals(Mesh(v, mesh.faces))
    lines = [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in v]
    lines += [f"vn {a:.5f} {b:.5f} {c:.5f}" for a, b, c in n]
    lines += [f"f {a + 1}//{a + 1} {b + 1}//{b + 1} {c + 1}//{c + 1}" for a, b, c in mesh.faces]
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    os.replace(tmp, path)
    return path
