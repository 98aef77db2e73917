"""Graph helpers for dependency analysis (stratification check, ground recursion)."""

from __future__ import annotations

from collections.abc import Callable, Hashable, Iterable

__all__ = ["post_order", "shortest_path", "strongly_connected"]


def shortest_path(graph: dict, start: Hashable, goal: Hashable) -> list | None:
    """Shortest path start -> ... -> goal in ``graph`` (node -> [(successor, ...), ...]), or None."""
    prev = {start: None}
    queue = [start]
    for node in queue:
        if node == goal:
            out = []
            while node is not None:
                out.append(node)
                node = prev[node]
            return out[::-1]
        for nxt, _, _ in graph.get(node, []):
            if nxt not in prev:
                prev[nxt] = node
                queue.append(nxt)
    return None


def strongly_connected(nodes: Iterable[Hashable], succ: Callable[[Hashable], Iterable[Hashable]]) -> dict:
    """Tarjan's strongly connected components (iterative); returns node -> component id."""
    index: dict = {}
    low: dict = {}
    comp: dict = {}
    stack: list = []
    on_stack: set = set()
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(succ(root)))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, it = work[-1]
            advanced = False
            for nxt in it:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(succ(nxt))))
                    advanced = True
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    comp[member] = node
                    if member == node:
                        break
    return comp


def post_order(
    roots: Iterable[Hashable], children: Callable[[Hashable], Iterable[Hashable]], skip: Iterable[Hashable] = ()
) -> list:
    """Nodes reachable from ``roots``, children before parents, each once (iterative: DAGs
    of circuits are deeper than Python's recursion limit). Nodes in ``skip`` are left out."""
    order: list = []
    seen = set(skip)
    for root in roots:
        if root in seen:
            continue
        stack = [(root, False)]
        while stack:
            n, done = stack.pop()
            if done:
                order.append(n)
                continue
            if n in seen:
                continue
            seen.add(n)
            stack.append((n, True))
            stack.extend((c, False) for c in children(n) if c not in seen)
    return order
