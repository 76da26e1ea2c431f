"""Whether a polygon ring crosses itself: outlines read from codes files must be simple rings."""

from __future__ import annotations

from collections.abc import Sequence

#: Edge pairs whose x ranges overlap that are tested at once (temporaries near 50 MB).
_PAIR_BLOCK = 1_000_000


def ring_crossing(ring: Sequence[tuple[float, float]]) -> tuple[int, int] | None:
    """The first pair of edges (i, j), i < j, that cross each other, or None for a simple ring.

    Edge k runs from point k to point k + 1 (the last back to the first); edges that share a
    point are not compared. A crossing is a proper one: each edge has the other's ends strictly
    on opposite sides, beyond 1e-12 of the ring's size squared (touching or collinear edges
    pass). Only edges whose x ranges overlap are compared (a sweep along x), so a ring of n
    points costs about n log n, not n^2.
    """
    import numpy as np

    a = np.asarray(ring, dtype=np.float64)
    n = len(a)
    if n < 4:
        return None
    b = np.roll(a, -1, axis=0)
    tol = 1e-12 * float(np.ptp(a, axis=0).max() or 1.0) ** 2
    lo_x, hi_x = np.minimum(a[:, 0], b[:, 0]), np.maximum(a[:, 0], b[:, 0])
    lo_y, hi_y = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
    order = np.argsort(lo_x, kind="stable")
    starts = lo_x[order]
    # in x order, edge order[k] overlaps (in x) the edges order[k + 1 : reach[k]]
    reach = np.searchsorted(starts, hi_x[order], side="right")
    counts = np.maximum(reach - np.arange(n) - 1, 0)

    def side(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Sign of the turn p -> q -> r per row, 0 within the tolerance."""
        cross = (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (
            r[:, 0] - p[:, 0]
        )
        return np.where(np.abs(cross) <= tol, 0, np.sign(cross))

    found: list[tuple[int, int]] = []
    cumulative = np.cumsum(counts)
    first = 0
    while first < n:
        # the rows of this block: as many as keep their candidate pairs within the block size
        done = cumulative[first - 1] if first else 0
        last = int(np.searchsorted(cumulative, done + _PAIR_BLOCK, side="right"))
        last = max(last, first + 1)
        rows = np.arange(first, min(last, n))
        k = counts[rows]
        i = np.repeat(order[rows], k)
        offset = np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k)
        j = order[np.repeat(rows + 1, k) + offset]
        keep = (lo_y[i] <= hi_y[j]) & (lo_y[j] <= hi_y[i])
        keep &= (np.abs(i - j) > 1) & (np.abs(i - j) != n - 1)  # no shared point
        i, j = i[keep], j[keep]
        s1 = side(a[i], b[i], a[j]) * side(a[i], b[i], b[j])
        s2 = side(a[j], b[j], a[i]) * side(a[j], b[j], b[i])
        hit = np.flatnonzero((s1 < 0) & (s2 < 0))
        found += [(int(min(i[h], j[h])), int(max(i[h], j[h]))) for h in hit]
        first = int(rows[-1]) + 1
    return min(found) if found else None
