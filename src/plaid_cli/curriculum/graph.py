"""A small generic directed acyclic graph: nodes in insertion order, edges ``a -> b``
meaning "a comes before b" (b uses a's result).

Like snakemake's and sqlmesh's DAGs, a cycle is reported with its path
(``a -> b -> c -> a``) rather than just "there is a cycle".
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable
from typing import Generic, TypeVar

N = TypeVar("N", bound=Hashable)


class CycleError(ValueError):
    """The graph has a cycle; ``path`` lists it with its first node repeated at the end."""

    def __init__(self, path: list):
        self.path = path
        super().__init__("cycle: " + " -> ".join(map(str, path)))


class DAG(Generic[N]):
    """Nodes and edges; topological order is stable (ties keep insertion order)."""

    def __init__(self) -> None:
        self._children: dict[N, list[N]] = {}
        self._parents: dict[N, list[N]] = {}

    def add_node(self, node: N) -> None:
        if node not in self._children:
            self._children[node] = []
            self._parents[node] = []

    def add_edge(self, before: N, after: N) -> None:
        """``before -> after``: ``after`` depends on ``before`` (adds missing nodes)."""
        self.add_node(before)
        self.add_node(after)
        if after not in self._children[before]:
            self._children[before].append(after)
            self._parents[after].append(before)

    def find_cycle(self) -> list[N] | None:
        """A cycle as a path ``[a, b, ..., a]`` following edges, or None if acyclic."""
        white, grey, black = 0, 1, 2
        color = {n: white for n in self._children}
        for root in self._children:
            if color[root] != white:
                continue
            # iterative DFS (a long chain of steps must not hit the recursion limit)
            stack: list[tuple[N, Iterable[N]]] = [(root, iter(self._children[root]))]
            path = [root]
            color[root] = grey
            while stack:
                node, it = stack[-1]
                nxt = next(it, None)
                if nxt is None:
                    stack.pop()
                    path.pop()
                    color[node] = black
                elif color[nxt] == grey:
                    return path[path.index(nxt):] + [nxt]
                elif color[nxt] == white:
                    color[nxt] = grey
                    stack.append((nxt, iter(self._children[nxt])))
                    path.append(nxt)
        return None

    def topological_order(self) -> list[N]:
        """Every node after all of its parents; raises CycleError with the cycle's path."""
        cycle = self.find_cycle()
        if cycle is not None:
            raise CycleError(cycle)
        indeg = {n: len(p) for n, p in self._parents.items()}
        rank = {n: i for i, n in enumerate(self._children)}
        ready = [n for n in self._children if indeg[n] == 0]
        out: list[N] = []
        while ready:
            # the earliest-inserted ready node first, so the order follows the file
            ready.sort(key=rank.__getitem__)
            n = ready.pop(0)
            out.append(n)
            for c in self._children[n]:
                indeg[c] -= 1
                if indeg[c] == 0:
                    ready.append(c)
        return out
