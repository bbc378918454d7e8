"""Communication graph (Section 2.1): adjacency among followers, leader pins, L, H.

Followers are numbered 1..N as in the paper, the leader is 0; arrays are 0-based
(row i is follower i + 1).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from fts_mj.errors import GraphError


@dataclass(frozen=True, eq=False)
class Graph:
    """An undirected weighted graph G among N followers, with the leader's pins b_i (Section 2.1)."""

    adjacency: np.ndarray  # (N, N) symmetric, zero diagonal, a_ij >= 0
    pins: np.ndarray  # (N,) leader weights a_i0 = b_i >= 0

    @property
    def n(self) -> int:
        """Number of followers N."""
        return self.adjacency.shape[0]

    @cached_property
    def laplacian(self) -> np.ndarray:
        """Laplacian L = diag(row sums of adjacency) − adjacency, (N, N)."""
        return np.diag(self.adjacency.sum(axis=1)) - self.adjacency

    @cached_property
    def H(self) -> np.ndarray:
        """H = L + diag(pins); positive definite under Assumption 2.1."""
        return self.laplacian + np.diag(self.pins)

    @cached_property
    def lambda_min_H(self) -> float:
        """Smallest eigenvalue λmin(H) of H = L + diag(pins)."""
        return float(np.linalg.eigvalsh(self.H)[0])

    def neighbours(self, agent: int) -> list[int]:
        """Follower ids (1-based) adjacent to follower ``agent`` (1-based)."""
        return [j + 1 for j in np.flatnonzero(self.adjacency[agent - 1])]

    def weight(self, receiver: int, sender: int) -> float:
        """a_ij with sender 0 the leader."""
        if sender == 0:
            return float(self.pins[receiver - 1])
        return float(self.adjacency[receiver - 1, sender - 1])

    @cached_property
    def edges(self) -> "EdgeList":
        """Directed links (receiver <- sender) sorted by receiver; sender 0 is the leader."""
        recv, send, w = [], [], []
        for i in range(self.n):
            if self.pins[i] > 0:
                recv.append(i + 1); send.append(0); w.append(self.pins[i])
            for j in np.flatnonzero(self.adjacency[i]):
                recv.append(i + 1); send.append(j + 1); w.append(self.adjacency[i, j])
        return EdgeList(np.array(recv, dtype=np.intp), np.array(send, dtype=np.intp), np.array(w, dtype=float), self.n)

    def unreachable(self) -> list[int]:
        """Followers with no path from the leader (Assumption 2.1 fails unless empty)."""
        seen = set(np.flatnonzero(self.pins > 0).tolist())
        frontier = list(seen)
        while frontier:
            i = frontier.pop()
            for j in np.flatnonzero(self.adjacency[i]):
                if j not in seen:
                    seen.add(int(j)); frontier.append(int(j))
        return [i + 1 for i in range(self.n) if i not in seen]


@dataclass(frozen=True, eq=False)
class EdgeList:
    """Directed links for neighbour sums over edges (linear in the number of links)."""

    recv: np.ndarray  # (E,) receiving follower, 1..N
    send: np.ndarray  # (E,) sending node, 0 (leader) .. N
    weight: np.ndarray  # (E,) a_ij
    n: int

    def __len__(self) -> int:
        return len(self.recv)


def build_graph(cfg, *, seed: int = 0, edges=None, pins=None, check: bool = True,
                keys: tuple[str, str] = ("network.edges", "network.pins")) -> Graph:
    """The graph of a ``NetworkConfig`` (or its estimator graph through ``edges``/``pins``);
    ``keys`` name the scenario keys the edges and pins came from, for the messages."""
    n = cfg.n_agents
    if edges is None:
        edges = topology_edges(cfg.topology, n, custom=cfg.edges, p=cfg.edge_probability, seed=seed)
    adjacency = np.zeros((n, n))
    seen: dict[frozenset, list] = {}
    for pair in edges:
        i, j = pair
        for v in (i, j):
            if not 1 <= v <= n:
                raise GraphError(f"edge {list(pair)} names follower {v}, but followers are 1..{n} (network.n_agents = {n})")
        if i == j:
            raise GraphError(f"edge {list(pair)} is a self-loop; edges join two different followers")
        # like a pin listed twice: an edge listed twice (either way round) is a mistake, not a weight
        if frozenset((i, j)) in seen:
            first = seen[frozenset((i, j))]
            also = "" if first == list(pair) else f" (as {first} and {list(pair)}: edges are undirected)"
            raise GraphError(f"{keys[0]} lists the edge {first} twice{also}")
        seen[frozenset((i, j))] = list(pair)
        adjacency[i - 1, j - 1] = adjacency[j - 1, i - 1] = 1.0
    pin_ids = resolve_pins(cfg.pins if pins is None else pins, n, key=keys[1])
    pin_vec = np.zeros(n)
    pin_vec[[p - 1 for p in pin_ids]] = 1.0
    graph = Graph(adjacency, pin_vec)
    if check:
        lost = graph.unreachable()
        if lost:
            raise GraphError(
                "Assumption 2.1 fails: followers " + ", ".join(map(str, lost))
                + f" have no path from the leader (pins: {pin_ids}); add edges or pins")
    return graph


def estimator_graph(cfg, graph: Graph, *, seed: int = 0) -> Graph:
    """G_B of (19): the same as G unless network.estimator_edges / estimator_pins are set."""
    if cfg.estimator_edges is None and cfg.estimator_pins is None:
        return graph
    edges = cfg.estimator_edges
    if edges is None:
        edges = [(i + 1, j + 1) for i, j in zip(*np.nonzero(np.triu(graph.adjacency)))]
    pins = cfg.estimator_pins if cfg.estimator_pins is not None else cfg.pins
    keys = ("network.estimator_edges" if cfg.estimator_edges is not None else "network.edges",
            "network.estimator_pins" if cfg.estimator_pins is not None else "network.pins")
    try:
        return build_graph(cfg, seed=seed, edges=edges, pins=pins, keys=keys)
    except GraphError as exc:
        raise GraphError(f"estimator graph G_B: {exc}") from None


def resolve_pins(pins, n: int, *, key: str = "network.pins") -> list[int]:
    """Follower ids (1-based) of a pins value; ``key`` names it in the messages."""
    if isinstance(pins, str):
        words = pins.split()
        if len(words) == 2 and words[0] == "first" and words[1].isdigit() and 1 <= int(words[1]) <= n:
            return list(range(1, int(words[1]) + 1))
        raise GraphError(f"{key} must be a list of followers or 'first K' with 1 <= K <= {n}, got {pins!r}")
    ids = list(pins)
    if not ids:
        raise GraphError(f"{key} is empty: the leader must talk to at least one follower (Assumption 2.1)")
    for p in ids:
        if not 1 <= p <= n:
            raise GraphError(f"{key} names follower {p}, but followers are 1..{n}")
    if len(set(ids)) != len(ids):
        raise GraphError(f"{key} lists a follower twice: {ids}")
    return ids


def topology_edges(name: str, n: int, *, custom=(), p: float = 0.3, seed: int = 0) -> list[tuple[int, int]]:
    """Undirected edges (1-based) of a named graph family."""
    if name == "custom":
        return [tuple(e) for e in custom]
    if custom:
        raise GraphError(f"network.edges is only read with network.topology = 'custom' (topology is {name!r})")
    if name == "ring":
        if n <= 2:
            return [(1, 2)] if n == 2 else []
        return [(i, i % n + 1) for i in range(1, n + 1)]
    if name == "path":
        return [(i, i + 1) for i in range(1, n)]
    if name == "star":
        return [(1, i) for i in range(2, n + 1)]
    if name == "complete":
        return [(i, j) for i in range(1, n + 1) for j in range(i + 1, n + 1)]
    if name == "grid":
        # 4-neighbour lattice of the scene layout (grid_cell), not of the numbering
        where = {grid_cell(k, n): k + 1 for k in range(n)}
        out = []
        for (r, c), a in sorted(where.items()):
            for nb in ((r, c + 1), (r + 1, c)):
                if nb in where:
                    out.append(tuple(sorted((a, where[nb]))))
        return sorted(out)
    if name == "random":
        # a random spanning tree (connected by construction) plus each other pair with prob. p
        rng = np.random.default_rng(seed)
        order = rng.permutation(n) + 1
        edges = {tuple(sorted((int(order[k]), int(order[rng.integers(0, k)])))) for k in range(1, n)}
        for i in range(1, n + 1):
            for j in range(i + 1, n + 1):
                if (i, j) not in edges and rng.random() < p:
                    edges.add((i, j))
        return sorted(edges)
    raise GraphError(f"unknown topology {name!r}")  # pragma: no cover - Literal-checked


def grid_cell(k: int, n: int) -> tuple[int, int]:
    """(row, column) of arm k (0-based) on the near-square grid, filled row by row in a snake
    (odd rows right to left): consecutive arms are neighbours, so a ring or a path of the
    numbering is drawn without crossing links."""
    cols = grid_columns(n)
    r, c = divmod(k, cols)
    return r, (cols - 1 - c) if r % 2 else c


def grid_columns(n: int) -> int:
    """Columns of the near-square grid used for N arms (scene layout and the grid graph)."""
    return int(np.ceil(np.sqrt(n)))
