"""Scene helpers shared by the views: part colours and per-segment mesh nodes.

viser's simple meshes take one colour, so a segmented object is drawn as one
mesh node per segment (``<root>/seg/<k>``), each holding only its own faces
and vertices. Relabelling assigns ``handle.color`` in place, and segmentation
edits assign ``handle.vertices`` / ``handle.faces`` in place inside
``server.atomic()``: re-adding nodes makes the browser reload them, and quick
follow-up clicks would then miss the mesh.
"""

from __future__ import annotations

import colorsys
import zlib
from collections.abc import Callable, Sequence

import numpy as np

from annotator.markup import escape

PART_PALETTE: tuple[tuple[int, int, int], ...] = (
    (230, 97, 1), (38, 120, 178), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (23, 190, 207), (188, 189, 34), (227, 119, 194),
)
"""Colours of part names, by position in the category vocabulary."""

UNLABELLED_GREYS: tuple[tuple[int, int, int], ...] = (
    (150, 150, 150), (185, 185, 185), (120, 120, 125), (205, 200, 195), (165, 160, 170),
)
"""Colours of unlabelled segments (cycled by segment id, so boundaries show)."""

SELECTED_COLOR = (255, 215, 0)
"""Colour of the selected segment."""


def part_color(name: str, vocabulary: Sequence[str]) -> tuple[int, int, int]:
    """Colour of part ``name``: the same in every view and for every instance."""
    if name in vocabulary:
        i = list(vocabulary).index(name)
        if i < len(PART_PALETTE):
            return PART_PALETTE[i]
    h = (zlib.crc32(name.encode()) % 360) / 360.0
    r, g, b = colorsys.hsv_to_rgb(h, 0.7, 0.85)
    return int(r * 255), int(g * 255), int(b * 255)


def segment_colors(names: Sequence[str | None], vocabulary: Sequence[str],
                   selected: int | None = None) -> np.ndarray:
    """(n_segments, 3) uint8 colour per segment from its part name (None = grey)."""
    out = np.empty((len(names), 3), dtype=np.uint8)
    for k, n in enumerate(names):
        out[k] = part_color(n, vocabulary) if n else UNLABELLED_GREYS[k % len(UNLABELLED_GREYS)]
    if selected is not None and 0 <= selected < len(names):
        out[selected] = SELECTED_COLOR
    return out


def legend_html(vocabulary: Sequence[str], present: Sequence[str] = ()) -> str:
    """An HTML legend of the part colours (parts present on the object in bold; names escaped)."""
    rows = []
    for n in vocabulary:
        r, g, b = part_color(n, vocabulary)
        weight = "bold" if n in present else "normal"
        rows.append(f'<span style="display:inline-block;width:0.9em;height:0.9em;'
                    f'background:rgb({r},{g},{b});margin-right:0.3em"></span>'
                    f'<span style="font-weight:{weight};margin-right:0.8em">{escape(n)}</span>')
    rows.append('<span style="display:inline-block;width:0.9em;height:0.9em;'
                'background:rgb(170,170,170);margin-right:0.3em"></span>unlabelled')
    return '<div style="font-size:0.85em;padding:0.2em 0.5em">' + "".join(rows) + "</div>"


def split_by_segment(vertices: np.ndarray, faces: np.ndarray, face_segment: np.ndarray,
                     n_segments: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per segment ``(vertices (n, 3) float32, faces (m, 3) uint32)`` holding only its faces.

    A segment's vertices keep their order in ``vertices`` (V, 3); ``faces`` (F, 3)
    int index them and ``face_segment`` (F,) int gives each face's segment.
    """
    order = np.argsort(face_segment, kind="stable")
    bounds = np.searchsorted(face_segment[order], np.arange(n_segments + 1))
    used = np.zeros(len(vertices), dtype=bool)
    new_index = np.empty(len(vertices), dtype=np.uint32)
    out = []
    for k in range(n_segments):
        fk = faces[order[bounds[k]:bounds[k + 1]]]
        used[:] = False
        used[fk.ravel()] = True
        keep = np.flatnonzero(used)  # a mask, not np.unique: no sort of 3 m indices
        new_index[keep] = np.arange(len(keep), dtype=np.uint32)
        out.append((np.asarray(vertices[keep], dtype=np.float32), new_index[fk]))
    return out


def closed_outward(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether no back face of the mesh can be seen from outside it.

    True when the surface is closed and consistently wound (every directed edge
    (a, b) of ``faces`` (F, 3) int occurs once, and so does (b, a)) and each
    connected piece encloses a positive volume (its normals point out).
    Drawing such a mesh front faces only looks the same from outside and
    halves what software WebGL rasterises.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return False
    n = len(vertices)
    a, b = f.ravel(), f[:, [1, 2, 0]].ravel()
    # Each undirected edge, with its direction in the lowest bit, sorted once: a closed,
    # consistently wound surface gives pairs (edge, forward), (edge, backward), each edge once.
    c = np.sort((np.minimum(a, b) * n + np.maximum(a, b)) * 2 + (a > b))
    if len(c) % 2 or np.any(a == b):
        return False
    first, second = c[0::2], c[1::2]
    if np.any(first >> 1 != second >> 1) or np.any(first & 1) or not np.all(second & 1) \
            or np.any(first[1:] >> 1 == second[:-1] >> 1):
        return False
    _, piece = connected_components(coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n)),
                                    directed=False)
    t = np.asarray(vertices, dtype=np.float64)[f]
    volume6 = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2]))
    return bool(np.all(np.bincount(piece[f[:, 0]], weights=volume6) > 0))


class SegmentedMesh:
    """An object drawn as one mesh node per segment, updated in place.

    Args:
        server: the ``viser.ViserServer`` (for ``atomic()``).
        scene: the scene API to draw into (a client's or the server's).
        root: node path prefix, e.g. ``/label/object``.
        position: (3,) world position of the object frame (no rotation), metres.
        on_click: called with ``(segment, event)`` when a segment is clicked.
    """

    def __init__(self, server, scene, root: str, *, position=(0.0, 0.0, 0.0),
                 on_click: Callable | None = None, on_drag: Callable | None = None,
                 opacity: float | None = None) -> None:
        self.server, self.scene, self.root = server, scene, root
        self.position = np.asarray(position, dtype=np.float64)
        self.on_click, self.on_drag, self.opacity = on_click, on_drag, opacity
        self.handles: list = []

    def _add(self, k: int, v: np.ndarray, f: np.ndarray, color, side: str) -> object:
        h = self.scene.add_mesh_simple(
            f"{self.root}/seg/{k}", v, f, color=tuple(int(c) for c in color),
            position=tuple(self.position), side=side, opacity=self.opacity,
            cast_shadow=False, receive_shadow=False)  # shadows double the software frame time
        if self.on_click is not None:
            h.on_click(lambda event, k=k: self.on_click(k, event))
        if self.on_drag is not None:
            h.on_drag(lambda event, k=k: self.on_drag(k, event))
        return h

    def show(self, vertices: np.ndarray, faces: np.ndarray, face_segment: np.ndarray,
             n_segments: int, colors: np.ndarray, *, closed: bool = False) -> None:
        """Draw (or redraw in place) the segments with ``colors`` (n_segments, 3) uint8.

        ``closed``: the mesh is :func:`closed_outward`, so back faces are culled
        (unless the mesh is see-through, when they show through the front).
        """
        pieces = split_by_segment(vertices, faces, np.asarray(face_segment), n_segments)
        side = "front" if closed and self.opacity is None else "double"
        with self.server.atomic():
            for k, (v, f) in enumerate(pieces):
                if k < len(self.handles):
                    h = self.handles[k]
                    h.vertices, h.faces = v, f
                    h.color = tuple(int(c) for c in colors[k])
                    if h.side != side:
                        h.side = side
                    h.visible = len(f) > 0
                else:
                    self.handles.append(self._add(k, v, f, colors[k], side))
            for h in self.handles[n_segments:]:
                h.remove()
            del self.handles[n_segments:]

    def recolor(self, colors: np.ndarray) -> None:
        """Assign new segment colours in place (the click-to-recolour path)."""
        with self.server.atomic():
            for h, c in zip(self.handles, colors, strict=False):
                c = tuple(int(x) for x in c)
                if tuple(h.color) != c:
                    h.color = c

    def set_visible(self, visible: bool) -> None:
        for h in self.handles:
            h.visible = visible

    def remove(self) -> None:
        for h in self.handles:
            h.remove()
        self.handles = []


def value_colors(values: np.ndarray, lo: float | None = None,
                 hi: float | None = None) -> np.ndarray:
    """(n, 3) uint8 colours of ``values`` (n,): red (low) through yellow to green (high)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    lo = float(np.nanmin(v)) if lo is None else lo
    hi = float(np.nanmax(v)) if hi is None else hi
    t = np.clip((v - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.ones_like(v)
    red = np.where(t < 0.5, 1.0, 2.0 * (1.0 - t))
    green = np.where(t < 0.5, 2.0 * t, 1.0)
    return (np.stack([red * 215 + 20, green * 190 + 30, np.full_like(t, 40)], axis=1)
            ).astype(np.uint8)


def colorbar_html(label: str, lo: float, hi: float) -> str:
    """A small HTML colour bar matching :func:`value_colors` (``label`` escaped)."""
    return ('<div style="font-size:0.85em;padding:0.2em 0.5em">'
            f'{escape(label)}: {lo:.3g} <span style="display:inline-block;width:8em;height:0.8em;'
            'background:linear-gradient(to right, rgb(235,30,40), rgb(235,220,40), '
            f'rgb(20,220,40))"></span> {hi:.3g}</div>')


def frame_camera(client, lo, hi, direction=(0.8, -1.1, 0.45)) -> None:
    """Point a client's camera at the box ``lo``..``hi`` (world, metres) from ``direction``."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    centre = (lo + hi) / 2
    size = float((hi - lo).max())
    cam = client.camera
    # viser's position setter keeps the view direction and moves look_at along: set it first.
    cam.up_direction = (0.0, 0.0, 1.0)
    cam.position = tuple(centre + np.asarray(direction) * size)
    cam.look_at = tuple(centre)
