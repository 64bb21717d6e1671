"""The analytic Voronoi diagram of the sites (section 5.1).

The discrete Voronoi image of sections 3-4 knows cells only to the pixel.  The effects of
section 5.2 need the exact diagram: each cell's polygon, which cells are neighbours, and
the edge they share.  The paper uses the incremental algorithm surveyed by Aurenhammer;
here each cell is the image rectangle [0, W] x [0, H] clipped by the bisectors of its
candidate neighbours (Sutherland-Hodgman, all cells at once).  Clipping by the bisector of
*any* other site never cuts into the true cell, so extra candidates cost time but never
correctness; a cell can only come out too large when a true neighbour is missing, which
the candidate rules below rule out:

* up to ``_ALL_PAIRS`` sites: every other site;
* collinear sites: the two sites next along the line (the cells are strips);
* otherwise the Delaunay neighbours (scipy/qhull, :func:`vitrail._voronoi.triangulate`:
  cocircular sets triangulated, sets qhull refuses joggled).  A neighbour lost to either
  shares only a point (a zero-length edge) with the cell, which changes no polygon.

Coordinates are continuous image coordinates: x to the right, y down, the image spans
[0, W] x [0, H] and pixel (row i, column j) has its centre at (j + 0.5, i + 0.5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels

__all__ = [
    "BORDER_BOTTOM",
    "BORDER_LEFT",
    "BORDER_RIGHT",
    "BORDER_TOP",
    "Diagram",
    "clip_convex",
    "edge_lines",
    "polygon_slots",
    "voronoi_diagram",
]

#: ``Diagram.across`` codes of the image border: y = 0, x = W, y = H, x = 0.
BORDER_TOP, BORDER_RIGHT, BORDER_BOTTOM, BORDER_LEFT = -1, -2, -3, -4
#: ``Diagram.across`` value of the padding slots after a cell's last vertex.
_PAD = -9

# Sets this small clip every cell by every other site: no triangulation to go wrong.
_ALL_PAIRS = 24
# Points within this distance (px) of a clipping line count as on it, and vertices closer
# than _MERGE are merged, so round-off makes no sliver edges.
_ON_LINE = 1e-9
_MERGE = 1e-8


@dataclass(frozen=True)
class Diagram:
    """Voronoi cells of the sites, clipped to the image rectangle.

    Attributes
    ----------
    shape : (H, W)
        The image the sites belong to; cells tile [0, W] x [0, H].
    sites : (N, 2) float64
        Site positions (x, y) in continuous image coordinates.
    vertices : (N, V, 2) float64
        Vertices of each cell's convex polygon, padded to a common V.  They run with
        positive orientation in (x, y) (counter-clockwise with y up, so clockwise on the
        screen, where y points down); slots at and after ``counts[i]`` repeat the last
        vertex.
    counts : (N,) int64
        Number of vertices of each cell (at least 3).
    across : (N, V) int64
        What lies across the edge from vertex t to vertex t + 1 of each cell: the index of
        the neighbouring cell, or a ``BORDER_*`` code (negative) for the image border.
    edges : (E, 2) int64
        Each edge shared by two cells, once, as (i, j) with i < j.
    edge_points : (E, 2, 2) float64
        The two end points (x, y) of each shared edge.
    """

    shape: tuple[int, int]
    sites: np.ndarray
    vertices: np.ndarray
    counts: np.ndarray
    across: np.ndarray
    edges: np.ndarray
    edge_points: np.ndarray

    def __len__(self) -> int:
        return len(self.sites)

    def polygon(self, i: int) -> np.ndarray:
        """``(k, 2) float64`` vertices of cell ``i``, positively oriented."""
        return self.vertices[i, : self.counts[i]]

    def polygons(self) -> list[np.ndarray]:
        """The polygon of every cell, in site order."""
        return [self.polygon(i) for i in range(len(self))]

    def slots(self) -> tuple[np.ndarray, np.ndarray]:
        """``valid`` and ``nxt`` of the padded polygons: see :func:`polygon_slots`."""
        return polygon_slots(self.counts, self.vertices.shape[1])

    def edge_ends(self) -> np.ndarray:
        """``(N, V, 2) float64``: where edge t of each cell ends, vertex ``nxt[i, t]``.

        Edge t runs from ``vertices[i, t]`` to ``edge_ends()[i, t]``; in the padding slots
        the value is the first vertex, so mask with ``slots()[0]``.
        """
        _, nxt = self.slots()
        return np.take_along_axis(self.vertices, nxt[..., None], axis=1)

    def areas(self) -> np.ndarray:
        """``(N,) float64`` area of every cell; they sum to W * H."""
        v = self.vertices
        valid, _ = self.slots()
        nxt = self.edge_ends()
        cross = v[..., 0] * nxt[..., 1] - v[..., 1] * nxt[..., 0]
        return 0.5 * np.where(valid, cross, 0.0).sum(axis=1)

    def neighbours(self) -> tuple[np.ndarray, np.ndarray]:
        """Adjacency of the cells as CSR ``(indptr (N+1,), indices)``, sorted per cell."""
        n = len(self)
        pairs = np.concatenate([self.edges, self.edges[:, ::-1]])
        order = np.lexsort((pairs[:, 1], pairs[:, 0]))
        pairs = pairs[order]
        indptr = np.zeros(n + 1, np.int64)
        np.cumsum(np.bincount(pairs[:, 0], minlength=n), out=indptr[1:])
        return indptr, pairs[:, 1].copy()


def voronoi_diagram(sites: np.ndarray, shape: tuple[int, int]) -> Diagram:
    """The Voronoi diagram of ``sites`` clipped to the image rectangle (section 5.1).

    Parameters
    ----------
    sites : (N, 2) array
        Distinct site positions (x, y) in continuous image coordinates, inside
        [0, W] x [0, H]; for a :class:`~vitrail.Pattern` use ``pattern.centres``.
    shape : (H, W)
        Image size in pixels.

    Returns
    -------
    Diagram
        Polygons that tile the rectangle exactly (no holes, no overlaps), each containing
        its site, with the adjacency of the cells and their shared edges.

    Raises
    ------
    ValueError
        If ``sites`` is empty or not of shape (N, 2).

    Examples
    --------
    >>> import numpy as np
    >>> d = voronoi_diagram(np.array([[2.5, 2.5], [7.5, 2.5]]), (5, 10))
    >>> d.polygon(0).tolist()
    [[0.0, 0.0], [5.0, 0.0], [5.0, 5.0], [0.0, 5.0]]
    >>> d.edges.tolist()
    [[0, 1]]
    """
    sites = np.asarray(sites, np.float64)
    if sites.ndim != 2 or sites.shape[1] != 2 or len(sites) == 0:
        raise ValueError(f"sites must be a non-empty (N, 2) array of (x, y), not {sites.shape}")
    h, w = int(shape[0]), int(shape[1])
    n = len(sites)
    candidates = _candidates(sites)
    # Start from the rectangle; its edges are the four border codes.
    rect = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]])
    vertices = np.broadcast_to(rect, (n, 4, 2)).copy()
    across = np.broadcast_to(
        np.array([BORDER_TOP, BORDER_RIGHT, BORDER_BOTTOM, BORDER_LEFT]), (n, 4)
    ).copy()
    counts = np.full(n, 4, np.int64)
    if _kernels.AVAILABLE:  # the same steps, cell by cell (numba)
        vertices, across, counts = _clipped_cells(sites, candidates, (h, w))
        edges, edge_points = _shared_edges(vertices, across, counts)
        return Diagram((h, w), sites, vertices, counts, across, edges, edge_points)
    for k in range(candidates.shape[1]):
        rows = np.nonzero(candidates[:, k] >= 0)[0]
        if len(rows) == 0:
            continue
        j = candidates[rows, k]
        # Keep the points nearer to site i than to site j: (p - mid) . (s_j - s_i) <= 0.
        d = sites[j] - sites[rows]
        length = np.hypot(d[:, 0], d[:, 1])
        normal = d / length[:, None]
        offset = (normal * (sites[j] + sites[rows]) * 0.5).sum(axis=1)
        vertices, across, counts = clip_convex(vertices, across, counts, rows, normal, offset, j)
    vertices, across, counts = _merge_close(vertices, across, counts)
    edges, edge_points = _shared_edges(vertices, across, counts)
    return Diagram((h, w), sites, vertices, counts, across, edges, edge_points)


def _clipped_cells(sites, candidates, shape, room=None):
    """The cells clipped by their candidates and merged, compiled, pieces of cells on
    :func:`vitrail._kernels.threads` threads: ``vertices``, ``across``, ``counts`` as the
    numpy steps of :func:`voronoi_diagram` make them.  Each cell gets ``room`` vertex slots
    (default 4 + K: a clip adds at most one vertex); when one needs more, all are clipped
    again with twice the room."""
    room = 4 + candidates.shape[1] if room is None else max(int(room), 1)
    while True:
        poly, lab, counts = _clip_cells(sites, candidates, shape, room)
        if counts.max(initial=0) <= room:
            vertices, across = _kernels.pad_polygons(poly, lab, counts, _PAD)
            return vertices, across, counts
        room *= 2


def _clip_cells(sites, candidates, shape, room):
    """One try of :func:`_clipped_cells`: ``(N, room)`` polygons, labels and counts."""
    h, w = shape
    n = len(sites)
    poly = np.empty((n, room, 2))
    lab = np.empty((n, room), np.int64)
    counts = np.zeros(n, np.int64)

    def clip(lo: int, hi: int) -> None:
        _kernels.voronoi_cells(
            lo, hi, sites, candidates, float(w), float(h), _ON_LINE, _MERGE, poly, lab, counts
        )

    _kernels.in_parallel(clip, n)
    return poly, lab, counts


def _candidates(sites: np.ndarray) -> np.ndarray:
    """``(N, K) int64`` candidate neighbours of each site, nearest first, padded with -1."""
    n = len(sites)
    if n == 1:
        return np.zeros((1, 0), np.int64)
    if n <= _ALL_PAIRS:
        cand = np.array([[j for j in range(n) if j != i] for i in range(n)], np.int64)
    else:
        cand = _collinear_neighbours(sites)
        if cand is None:
            cand = _delaunay_neighbours(sites)
    # Nearest first: the polygon shrinks early and later clips touch fewer vertices.
    if _kernels.AVAILABLE:
        return _kernels.nearest_first(sites, np.ascontiguousarray(cand, np.int64))
    safe = np.maximum(cand, 0)
    dist = np.hypot(*(sites[safe] - sites[:, None, :]).transpose(2, 0, 1))
    dist[cand < 0] = np.inf
    order = np.argsort(dist, axis=1, kind="stable")
    return np.take_along_axis(cand, order, axis=1)


def _collinear_neighbours(sites: np.ndarray) -> np.ndarray | None:
    """Previous and next site along the line when all sites are collinear, else None."""
    p0 = sites[0]
    far = sites[np.argmax(((sites - p0) ** 2).sum(axis=1))]
    d = far - p0
    cross = (sites[:, 0] - p0[0]) * d[1] - (sites[:, 1] - p0[1]) * d[0]
    if np.abs(cross).max() > 1e-9 * (d @ d):
        return None
    order = np.argsort((sites - p0) @ d, kind="stable")
    n = len(sites)
    cand = np.full((n, 2), -1, np.int64)
    cand[order[1:], 0] = order[:-1]
    cand[order[:-1], 1] = order[1:]
    return cand


def _delaunay_neighbours(sites: np.ndarray) -> np.ndarray:
    """Delaunay neighbours as a padded ``(N, K)`` table."""
    from scipy.spatial import QhullError, cKDTree  # on first use, not at import

    from ._voronoi import triangulate

    n = len(sites)
    try:
        indptr, indices = triangulate(sites).vertex_neighbor_vertices
    except (QhullError, ValueError):
        # Not expected for distinct, non-collinear sites; a generous k-nearest set keeps the
        # diagram a tiling (extra candidates never cut a true cell) if it ever happens.
        k = min(n - 1, 32)
        _, idx = cKDTree(sites).query(sites, k + 1)
        return np.asarray(idx[:, 1:], np.int64)
    deg = np.diff(indptr)
    cand = np.full((n, int(deg.max())), -1, np.int64)
    col = np.arange(len(indices)) - np.repeat(indptr[:-1], deg)
    cand[np.repeat(np.arange(n), deg), col] = indices
    return cand


def polygon_slots(counts: np.ndarray, cap: int) -> tuple[np.ndarray, np.ndarray]:
    """Which slots of padded polygons hold a vertex, and where each edge ends.

    Polygons are stored as in :class:`Diagram`: polygon i has ``counts[i]`` vertices (0 for
    an empty one) in the first slots of ``cap``.

    Returns
    -------
    valid : (N, cap) bool
        Slot t holds a vertex of polygon i (``t < counts[i]``).
    nxt : (N, cap) int64
        The slot of the vertex after slot t: t + 1, or 0 after the last vertex (and in
        the padding), so edge t of polygon i runs from vertex t to vertex ``nxt[i, t]``.
    """
    t = np.arange(cap)[None, :]
    return t < counts[:, None], np.where(t + 1 < counts[:, None], t + 1, 0)


def edge_lines(vertices: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inward unit normals ``(N, V, 2)`` and offsets ``(N, V)`` of padded polygons' edges.

    For positively oriented polygons (as in :class:`Diagram`, the inside on the left of
    each edge), the signed distance of a point p from edge t of polygon i, positive
    inside, is ``normal[i, t] . p - offset[i, t]``, in the units of ``vertices`` (the
    renderers pass them in output pixels).  A zero-length edge gets a zero normal.
    """
    if _kernels.AVAILABLE:
        inward = np.empty(vertices.shape)
        offset = np.empty(vertices.shape[:2])
        _kernels.polygon_lines(
            np.ascontiguousarray(vertices, np.float64), np.asarray(counts, np.int64), inward,
            offset,
        )  # fmt: skip
        return inward, offset
    _, nxt = polygon_slots(counts, vertices.shape[1])
    e = np.take_along_axis(vertices, nxt[..., None], axis=1) - vertices
    length = np.hypot(e[..., 0], e[..., 1])
    inward = np.stack([-e[..., 1], e[..., 0]], axis=2)
    inward /= np.where(length > 0, length, 1.0)[..., None]
    return inward, (inward * vertices).sum(axis=2)


def clip_convex(
    vertices: np.ndarray,
    across: np.ndarray,
    counts: np.ndarray,
    rows: np.ndarray,
    normal: np.ndarray,
    offset: np.ndarray,
    label: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Clip the convex polygons ``rows`` by the half-planes ``normal . p <= offset``.

    One Sutherland-Hodgman step for many polygons at once.  The edge that the clip makes
    along the line gets ``label`` in ``across``; the others keep theirs.

    Parameters
    ----------
    vertices : (N, V, 2) float64
    across : (N, V) int64
    counts : (N,) int64
        Padded polygons, as in :class:`Diagram` (a count may be 0 for an empty polygon).
    rows : (M,) int
        The polygons to clip.
    normal : (M, 2) float64
        Unit normals of the lines.
    offset : (M,) float64
    label : (M,) int64

    Returns
    -------
    vertices, across, counts
        New arrays; V may grow by one.
    """
    sub = vertices[rows]
    lab = across[rows]
    cnt = counts[rows]
    m, cap = sub.shape[:2]
    if _kernels.AVAILABLE:
        full = np.zeros((m, 2 * cap, 2))
        full_lab = np.full((m, 2 * cap), _PAD, np.int64)
        new_cnt = np.zeros(m, np.int64)
        _kernels.clip_polygons(
            sub, lab, np.asarray(cnt, np.int64), np.asarray(normal, np.float64),
            np.asarray(offset, np.float64), np.asarray(label, np.int64), _ON_LINE, full,
            full_lab, new_cnt,
        )  # fmt: skip
        new_cap = max(int(new_cnt.max(initial=0)), 1)
        out, out_lab = full[:, :new_cap].copy(), full_lab[:, :new_cap].copy()
    else:
        out, out_lab, new_cnt = _clip_numpy(sub, lab, cnt, normal, offset, label)
        new_cap = out.shape[1]
    _pad_last(out, out_lab, new_cnt)
    width = max(new_cap, vertices.shape[1])
    if width > vertices.shape[1]:
        vertices = _widen(vertices, counts, width)
        across = np.pad(across, ((0, 0), (0, width - across.shape[1])), constant_values=_PAD)
    else:
        vertices = vertices.copy()
        across = across.copy()
    vertices[rows, :new_cap] = out
    across[rows, :new_cap] = out_lab
    if new_cap < width:
        vertices[rows, new_cap:] = out[:, -1:, :]
        across[rows, new_cap:] = _PAD
    counts = counts.copy()
    counts[rows] = new_cnt
    return vertices, across, counts


def _clip_numpy(sub, lab, cnt, normal, offset, label):
    """:func:`clip_convex`'s step in numpy: the clipped polygons, not yet padded."""
    m, cap = sub.shape[:2]
    valid, nxt = polygon_slots(cnt, cap)
    side = sub[..., 0] * normal[:, 0:1] + sub[..., 1] * normal[:, 1:2] - offset[:, None]
    inside = side <= _ON_LINE
    side_n = np.take_along_axis(side, nxt, axis=1)
    inside_n = np.take_along_axis(inside, nxt, axis=1)
    sub_n = np.take_along_axis(sub, nxt[..., None], axis=1)
    keep = valid & inside
    cut = valid & (inside != inside_n)
    denom = np.where(cut, side - side_n, 1.0)
    frac = np.where(cut, side / denom, 0.0)
    cut_point = sub + (sub_n - sub) * frac[..., None]
    # Leaving the half-plane, the new edge runs along the clip line; entering, the old edge
    # carries on to the next vertex.
    cut_label = np.where(inside, label[:, None], lab)
    flags = np.stack([keep, cut], axis=2).reshape(m, 2 * cap)
    points = np.stack([sub, cut_point], axis=2).reshape(m, 2 * cap, 2)
    labels = np.stack([lab, cut_label], axis=2).reshape(m, 2 * cap)
    new_cnt = flags.sum(axis=1)
    new_cap = max(int(new_cnt.max()), 1)
    r, c = np.nonzero(flags)
    pos = (np.cumsum(flags, axis=1) - 1)[r, c]
    out = np.zeros((m, new_cap, 2))
    out_lab = np.full((m, new_cap), _PAD, np.int64)
    out[r, pos] = points[r, c]
    out_lab[r, pos] = labels[r, c]
    return out, out_lab, new_cnt


def _widen(vertices: np.ndarray, counts: np.ndarray, width: int) -> np.ndarray:
    """Pad ``vertices`` to ``width`` slots, repeating each polygon's last vertex."""
    extra = width - vertices.shape[1]
    last = vertices[np.arange(len(vertices)), np.maximum(counts - 1, 0)]
    return np.concatenate([vertices, np.repeat(last[:, None, :], extra, axis=1)], axis=1)


def _pad_last(vertices: np.ndarray, across: np.ndarray, counts: np.ndarray) -> None:
    """Fill the slots after each polygon's last vertex with that vertex, in place."""
    valid, _ = polygon_slots(counts, vertices.shape[1])
    pad = ~valid
    if pad.any():
        last = vertices[np.arange(len(vertices)), np.maximum(counts - 1, 0)]
        r, c = np.nonzero(pad)
        vertices[r, c] = last[r]
        across[r, c] = _PAD


def _merge_close(vertices, across, counts):
    """Drop vertices that round-off put on top of the next one (zero-length edges)."""
    valid, nxt = polygon_slots(counts, vertices.shape[1])
    step = np.take_along_axis(vertices, nxt[..., None], axis=1) - vertices
    # Dropping vertex t removes the zero-length edge t -> t + 1; edge t - 1 now ends where
    # vertex t + 1 is (the same point), so every other label stays right.
    keep = valid & (np.hypot(step[..., 0], step[..., 1]) >= _MERGE)
    ok = keep.sum(axis=1) >= 3
    keep[~ok] = valid[~ok]
    new_cnt = keep.sum(axis=1)
    new_cap = int(new_cnt.max())
    r, c = np.nonzero(keep)
    pos = (np.cumsum(keep, axis=1) - 1)[r, c]
    out = np.zeros((len(vertices), new_cap, 2))
    out_lab = np.full((len(vertices), new_cap), _PAD, np.int64)
    out[r, pos] = vertices[r, c]
    out_lab[r, pos] = across[r, c]
    _pad_last(out, out_lab, new_cnt)
    return out, out_lab, new_cnt.astype(np.int64)


def _shared_edges(vertices, across, counts):
    """Each edge between two cells once, (i < j), with its end points."""
    if _kernels.AVAILABLE:  # the same choice, cell by cell (numba)
        return _kernels.shared_edges(
            np.ascontiguousarray(vertices, np.float64), np.ascontiguousarray(across, np.int64),
            np.asarray(counts, np.int64),
        )  # fmt: skip
    valid, nxt = polygon_slots(counts, vertices.shape[1])
    i, s = np.nonzero(valid & (across >= 0))
    j = across[i, s]
    a, b = vertices[i, s], vertices[i, nxt[i, s]]
    # Normally both cells list the edge; take it from the lower index, or from the other
    # cell if round-off merged it away on one side only.
    lo = np.minimum(i, j)
    hi = np.maximum(i, j)
    key = lo * len(vertices) + hi
    order = np.lexsort((i != lo, key))
    key = key[order]
    first = np.ones(len(key), bool)
    first[1:] = key[1:] != key[:-1]
    sel = order[first]
    edges = np.stack([lo[sel], hi[sel]], axis=1).astype(np.int64)
    swap = (i[sel] != lo[sel])[:, None]
    p0 = np.where(swap, b[sel], a[sel])
    p1 = np.where(swap, a[sel], b[sel])
    return edges, np.stack([p0, p1], axis=1)
