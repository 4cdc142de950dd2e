"""Navigation lattice, geodesic distances, n* and the oracle on hand-made plans."""

from collections import deque

import numpy as np
import pytest

from trainer.sim.floorplan import custom_plan
from trainer.sim.navgraph import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, NavGraph
from trainer.sim.scene import graph_from_plan


def node_at(graph: NavGraph, x: float, y: float) -> int:
    return graph.nearest_node(np.array([x, y]), tolerance=1e-6)


def test_open_room_lattice():
    graph = graph_from_plan(custom_plan([(0, 0, 4, 4)], grid=0.5))
    assert graph.num_nodes == 16
    assert len(graph.edges()) == 2 * 4 * 3
    a = node_at(graph, 0.25, 0.25)
    # Heading 0 faces +y, 1 faces -x, 2 faces -y, 3 faces +x (habitat rotations).
    assert graph.neighbors[a, 0] == node_at(graph, 0.25, 0.75)
    assert graph.neighbors[a, 3] == node_at(graph, 0.75, 0.25)
    assert graph.neighbors[a, 1] == -1 and graph.neighbors[a, 2] == -1
    b = node_at(graph, 1.75, 1.75)
    assert graph.geodesic(a, b) == pytest.approx(3.0)  # 6 hops of 0.5 m


def test_wall_blocks_and_door_lets_exactly_one_edge_through():
    rooms = [(0, 0, 6, 6), (6, 0, 12, 6)]
    closed = graph_from_plan(custom_plan(rooms, grid=0.5))
    # Without a door the two rooms are separate; the graph keeps the larger (here: the first).
    assert closed.num_nodes == 36
    opened = graph_from_plan(custom_plan(rooms, doors=[(0, 1)], grid=0.5))
    assert opened.num_nodes == 72
    crossing = [(a, b) for a, b in opened.edges() if (opened.positions[[a, b], 0] < 3).sum() == 1]
    assert len(crossing) == 1
    a = node_at(opened, 0.25, 0.25)
    b = node_at(opened, 5.75, 0.25)
    door_y = opened.positions[crossing[0][0], 1]
    hops = (
        round((2.75 - 0.25 + abs(door_y - 0.25)) / 0.5)
        + 1
        + round((5.75 - 3.25 + abs(door_y - 0.25)) / 0.5)
    )
    assert opened.hops[a, b] == hops


def brute_force_n_star(graph: NavGraph, start: int, heading: int, goal: int) -> int:
    seen = {(start, heading): 0}
    queue = deque([(start, heading)])
    while queue:
        node, k = queue.popleft()
        if node == goal:
            return seen[(node, k)] + 1
        nxt = [(node, (k + 1) % 4), (node, (k - 1) % 4)]
        if graph.neighbors[node, k] >= 0:
            nxt.append((int(graph.neighbors[node, k]), k))
        for s in nxt:
            if s not in seen:
                seen[s] = seen[(node, k)] + 1
                queue.append(s)
    raise AssertionError("unreachable")


def test_n_star_matches_breadth_first_search():
    plan = custom_plan([(0, 0, 6, 6), (6, 0, 12, 6), (0, 6, 12, 10)], doors=[(0, 1), (1, 2)])
    graph = graph_from_plan(plan)
    rng = np.random.default_rng(0)
    for _ in range(40):
        s, g = rng.integers(graph.num_nodes, size=2)
        k = int(rng.integers(4))
        assert graph.num_action(int(s), k, int(g)) == brute_force_n_star(graph, int(s), k, int(g))


def test_n_star_counts_turns_and_stop():
    graph = graph_from_plan(custom_plan([(0, 0, 8, 2)], grid=0.5))
    a, b = node_at(graph, 0.25, 0.25), node_at(graph, 3.75, 0.25)
    assert graph.num_action(a, 3, b) == 7 + 1  # facing the goal: 7 forward + STOP
    assert graph.num_action(a, 1, b) == 2 + 7 + 1  # facing away: two turns first
    assert graph.num_action(a, 0, b) == 1 + 7 + 1


def test_oracle_follows_a_hop_shortest_path_with_n_star_actions():
    plan = custom_plan([(0, 0, 6, 6), (6, 0, 12, 6), (0, 6, 12, 10)], doors=[(0, 1), (1, 2)])
    graph = graph_from_plan(plan)
    start, goal = node_at(graph, 0.25, 0.25), node_at(graph, 5.75, 4.75)
    heading = 0
    assert graph.is_action_consistent(start, heading, goal)
    node, k, actions, hops = start, heading, 0, 0
    while True:
        a = graph.oracle_action(node, k, goal)
        actions += 1
        if a == STOP:
            break
        if a == MOVE_FORWARD:
            node = int(graph.neighbors[node, k])
            hops += 1
        elif a == TURN_LEFT:
            k = (k + 1) % 4
        elif a == TURN_RIGHT:
            k = (k - 1) % 4
    assert node == goal
    assert hops == graph.hops[start, goal]
    assert actions == graph.num_action(start, heading, goal)
    path = graph.shortest_path(start, heading, goal)
    assert path[0] == start and path[-1] == goal and len(path) == hops + 1
