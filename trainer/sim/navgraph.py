"""Navigation graph: a 4-neighbour lattice, geodesic distances and n* (docs/SIMULATOR.md).

Headings follow habitat: heading ``k`` is the rotation ``90 * k`` degrees about the up axis, and
the agent then looks along ``(-sin, cos)`` of that angle in plan coordinates (x east, y north).
So k = 0 faces +y, 1 faces -x, 2 faces -y, 3 faces +x; TURN_LEFT adds one, TURN_RIGHT subtracts.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra, shortest_path

STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2, 3

# Unit step of each heading in lattice cells (di, dj).
HEADING_STEPS = np.array([[0, 1], [-1, 0], [0, -1], [1, 0]], dtype=np.int64)

# Lexicographic cost used to find, among the hop-shortest paths, the one with fewest turns.
_HOP_WEIGHT = 4096


def heading_from_degrees(degrees: float) -> int:
    """Nearest lattice heading for a rotation angle; raises if it is not a multiple of 90."""
    k = round(degrees / 90.0)
    if abs(degrees - 90.0 * k) > 1.0:
        raise ValueError(f"rotation {degrees:.2f} deg is not a multiple of 90 deg")
    return k % 4


def obstacle_clearance(points: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Distance from each point (P, 2) to the nearest axis-aligned rectangle (M, 4: x0 y0 x1 y1)."""
    if len(rects) == 0:
        return np.full(len(points), np.inf)
    px, py = points[:, 0:1], points[:, 1:2]
    dx = np.maximum(np.maximum(rects[None, :, 0] - px, px - rects[None, :, 2]), 0.0)
    dy = np.maximum(np.maximum(rects[None, :, 1] - py, py - rects[None, :, 3]), 0.0)
    return np.sqrt(dx * dx + dy * dy).min(axis=1)


def segment_clearance(a: np.ndarray, b: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Distance from each axis-aligned segment a->b (P, 2) to the nearest rectangle.

    Exact for horizontal and vertical segments: the gap along the segment's axis is an interval
    gap, the gap across it a point gap.
    """
    if len(rects) == 0:
        return np.full(len(a), np.inf)
    lo = np.minimum(a, b)[:, None, :]
    hi = np.maximum(a, b)[:, None, :]
    r_lo = rects[None, :, 0:2]
    r_hi = rects[None, :, 2:4]
    gap = np.maximum(np.maximum(r_lo - hi, lo - r_hi), 0.0)
    return np.sqrt((gap * gap).sum(axis=2)).min(axis=1)


def lattice_edges(
    cell_mask: np.ndarray, grid: float, rects: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Free lattice nodes and walkable edges of a floor plan.

    A node is a cell centre inside the plan with ``radius`` of clearance from every obstacle
    rectangle; an edge joins 4-neighbours whose connecting segment keeps that clearance.
    Returns the (i, j) indices of the free nodes and the edges as pairs of row numbers.
    """
    ij = np.argwhere(cell_mask)
    centres = (ij + 0.5) * grid
    free = obstacle_clearance(centres, rects) >= radius
    ij = ij[free]
    centres = centres[free]
    index = -np.ones(cell_mask.shape, dtype=np.int64)
    index[ij[:, 0], ij[:, 1]] = np.arange(len(ij))
    edges = []
    for di, dj in ((1, 0), (0, 1)):
        ni, nj = ij[:, 0] + di, ij[:, 1] + dj
        inside = (ni < cell_mask.shape[0]) & (nj < cell_mask.shape[1])
        src = np.flatnonzero(inside)
        dst = index[ni[inside], nj[inside]]
        src, dst = src[dst >= 0], dst[dst >= 0]
        ok = segment_clearance(centres[src], centres[dst], rects) >= radius
        edges.append(np.stack([src[ok], dst[ok]], axis=1))
    return ij, np.concatenate(edges)


def largest_component(num_nodes: int, edges: np.ndarray) -> np.ndarray:
    """Boolean mask of the nodes in the largest connected component."""
    if num_nodes == 0:
        return np.zeros(0, dtype=bool)
    adj = csr_matrix(
        (np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(num_nodes, num_nodes)
    )
    _, labels = connected_components(adj, directed=False)
    return labels == np.bincount(labels).argmax()


@dataclass(eq=False)
class NavGraph:
    """A 4-connected navigation lattice.

    ``positions`` are node coordinates in metres (plan frame, x east, y north); ``neighbors[n, k]``
    is the node reached by MOVE_FORWARD from ``n`` with heading ``k``, or -1 (a collision).
    """

    grid: float
    positions: np.ndarray
    neighbors: np.ndarray
    _hops: np.ndarray | None = field(default=None, repr=False)
    _costs: dict = field(default_factory=dict, repr=False)

    @classmethod
    def from_edges(cls, grid: float, positions: np.ndarray, edges: np.ndarray) -> NavGraph:
        positions = np.asarray(positions, dtype=np.float64)
        neighbors = -np.ones((len(positions), 4), dtype=np.int32)
        for a, b in np.asarray(edges, dtype=np.int64).reshape(-1, 2):
            step = np.rint((positions[b] - positions[a]) / grid).astype(np.int64)
            for k, heading_step in enumerate(HEADING_STEPS):
                if np.array_equal(step, heading_step):
                    neighbors[a, k], neighbors[b, (k + 2) % 4] = b, a
                    break
            else:
                raise ValueError(f"edge {a}-{b} does not join lattice neighbours")
        return cls(grid=grid, positions=positions, neighbors=neighbors)

    @property
    def num_nodes(self) -> int:
        return len(self.positions)

    def edges(self) -> np.ndarray:
        """Each undirected edge once, as (a, b) with a < b."""
        a, k = np.nonzero(self.neighbors >= 0)
        b = self.neighbors[a, k]
        keep = a < b
        return np.stack([a[keep], b[keep]], axis=1)

    @property
    def hops(self) -> np.ndarray:
        """All-pairs geodesic distance in lattice steps, (N, N) int32 (-1 if unreachable)."""
        if self._hops is None:
            e = self.edges()
            n = self.num_nodes
            adj = csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
            d = shortest_path(adj, directed=False, unweighted=True)
            d[~np.isfinite(d)] = -1
            self._hops = d.astype(np.int32)
        return self._hops

    def geodesic(self, a: int, b: int) -> float:
        return float(self.hops[a, b]) * self.grid

    def nearest_node(self, xy: np.ndarray, tolerance: float | None = None) -> int:
        d = np.linalg.norm(self.positions - np.asarray(xy, dtype=np.float64)[:2], axis=1)
        n = int(d.argmin())
        if tolerance is not None and d[n] > tolerance:
            raise ValueError(f"position {tuple(np.round(xy, 3))} is {d[n]:.3f} m from any node")
        return n

    def _transitions(self) -> tuple[np.ndarray, np.ndarray, int]:
        """Transitions over states s = 4 * node + heading: turns first, then forward moves."""
        n = self.num_nodes
        s = np.arange(4 * n)
        node, k = s // 4, s % 4
        left = 4 * node + (k + 1) % 4
        right = 4 * node + (k - 1) % 4
        fwd_ok = self.neighbors[node, k] >= 0
        fwd = 4 * self.neighbors[node[fwd_ok], k[fwd_ok]] + k[fwd_ok]
        src = np.concatenate([s, s, s[fwd_ok]])
        dst = np.concatenate([left, right, fwd])
        return src, dst, int(fwd_ok.sum())

    def action_costs(self, goal: int) -> tuple[np.ndarray, np.ndarray]:
        """Cost-to-go tables towards ``goal``, both (N, 4), computed once per goal.

        ``n_star[node, heading]`` is the fewest actions that end with STOP on the goal (turns,
        forward steps and the STOP itself: SoundSpaces' num_action). ``lex`` orders the ways to
        reach the goal first by forward steps, then by turns: ``lex // 4096`` forward steps and
        ``lex % 4096`` turns (the hop-shortest path with fewest turns).
        """
        if goal not in self._costs:
            src, dst, n_fwd = self._transitions()
            n_turn = len(src) - n_fwd
            size = 4 * self.num_nodes
            goals = 4 * goal + np.arange(4)
            tables = []
            for fwd_cost in (1.0, float(_HOP_WEIGHT)):
                w = np.concatenate([np.ones(n_turn), np.full(n_fwd, fwd_cost)])
                # Reverse the edges: distances *to* the goal states.
                rev = csr_matrix((w, (dst, src)), shape=(size, size))
                d = dijkstra(rev, directed=True, indices=goals, min_only=True)
                d[~np.isfinite(d)] = -1
                tables.append(d.astype(np.int64).reshape(-1, 4))
            n_star = np.where(tables[0] >= 0, tables[0] + 1, -1)
            self._costs[goal] = (n_star, tables[1])
        return self._costs[goal]

    def num_action(self, start: int, heading: int, goal: int) -> int:
        return int(self.action_costs(goal)[0][start, heading])

    def is_action_consistent(self, start: int, heading: int, goal: int) -> bool:
        """True when a hop-shortest path also needs only n* actions.

        Then one agent can score SPL = SNA = 1 at once; on a lattice with clutter the two can
        disagree (a longer path with fewer turns), and such episodes are not generated.
        """
        n_star, lex = self.action_costs(goal)
        hops, turns = divmod(int(lex[start, heading]), _HOP_WEIGHT)
        return hops == self.hops[start, goal] and hops + turns + 1 == n_star[start, heading]

    def oracle_action(self, node: int, heading: int, goal: int) -> int:
        """The next action of the hop-shortest, fewest-turn path (STOP on the goal)."""
        if node == goal:
            return STOP
        lex = self.action_costs(goal)[1]
        nxt = self.neighbors[node, heading]
        options = [
            (_HOP_WEIGHT + lex[nxt, heading] if nxt >= 0 else np.inf, MOVE_FORWARD),
            (1 + lex[node, (heading + 1) % 4], TURN_LEFT),
            (1 + lex[node, (heading - 1) % 4], TURN_RIGHT),
        ]
        return min(options)[1]

    def shortest_path(self, start: int, heading: int, goal: int) -> list[int]:
        """Nodes visited by the oracle from (start, heading) to the goal, both included."""
        node, path = start, [start]
        for _ in range(4 * self.num_nodes + 4):
            action = self.oracle_action(node, heading, goal)
            if action == STOP:
                return path
            if action == MOVE_FORWARD:
                node = int(self.neighbors[node, heading])
                path.append(node)
            else:
                heading = (heading + (1 if action == TURN_LEFT else -1)) % 4
        raise ValueError(f"goal {goal} is not reachable from node {start}")
