"""A Figure's rigid parts merged into one vertex array per shading kind, posed per frame in numpy.

A renderer pays a fixed cost for every draw (pyrender's Python bookkeeping per primitive and pass), so the 17
parts of an avatar drawn one by one cost more than their pixels. Merged, the whole figure is one draw per pass;
each frame its vertices are moved here (one gather and one matrix product) and uploaded once. A part not seen in
a frame collapses to a point, which draws nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from morphlab.stimuli.render.figure import Figure


@dataclass(frozen=True, eq=False)
class Skin:
    """Parts ``parts`` of a figure as one mesh: part-local vertices, normals and colours (float32, as uploaded),
    triangle indices.

    ``part[v]`` is the index (into the figure's parts) that vertex v moves with.
    """

    parts: np.ndarray
    part: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    colors: np.ndarray
    faces: np.ndarray

    def vertices(self, poses: np.ndarray, visible: np.ndarray) -> np.ndarray:
        """(V, 10) float32 rows of world position, normal and RGBA colour, for one frame's (N, 4, 4) poses and
        (N,) visibility: the layout of a pyrender vertex buffer with normals and colours."""
        # each vertex's [R | t], gathered in float32 (half the bytes of a float64 fancy-index gather: 0.4 vs 0.7 ms)
        m = np.take((poses[self.parts, :3] * visible[self.parts, None, None]).astype(np.float32), self.part, axis=0)
        out = np.empty((len(self.part), 10), np.float32)
        out[:, :3] = np.einsum("vij,vj->vi", m[:, :, :3], self.positions) + m[:, :, 3]
        out[:, 3:6] = np.einsum("vij,vj->vi", m[:, :, :3], self.normals)
        out[:, 6:] = self.colors
        return out


def skins(figure: Figure, colors: dict[str, np.ndarray], kind: dict[str, str]) -> dict[str, Skin]:
    """One Skin per shading kind (``kind[color name]``), its vertices coloured RGBA ``colors[color name]``."""
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(figure.colors):
        groups.setdefault(kind[name], []).append(i)
    out = {}
    for k, parts in groups.items():
        meshes = [figure.meshes[i] for i in parts]
        sizes = [len(m.vertices) for m in meshes]
        starts = np.cumsum([0, *sizes[:-1]])
        out[k] = Skin(
            parts=np.array(parts),
            part=np.repeat(np.arange(len(parts)), sizes),
            positions=np.concatenate([m.vertices for m in meshes]).astype(np.float32),
            normals=np.concatenate([m.vertex_normals for m in meshes]).astype(np.float32),
            colors=np.concatenate(
                [np.tile([*colors[figure.colors[i]], 1.0], (n, 1)) for i, n in zip(parts, sizes, strict=True)]
            ).astype(np.float32),
            faces=np.concatenate([m.faces + s for m, s in zip(meshes, starts, strict=True)]),
        )
    return out
