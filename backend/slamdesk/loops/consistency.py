"""Loops that disagree with the loops around them: pairwise consistency, as in PCM (Mangelson et
al. 2018, "Pairwise Consistent Measurement Set Maximization").

Two loops (a1, b1, z1) and (a2, b2, z2) close a cycle with the map's own estimate between their
ends: a1 -> a2 (estimate) -> b2 (loop 2) -> b1 (estimate) -> a1 (loop 1 reversed). If both are
right, the cycle comes back to where it started, up to the drift of the estimate along the two
short stretches a1..a2 and b1..b2. A match at another place that looks the same (the next bay of
a corridor, the other end of a repeated office) moves its node by metres where its neighbours move
theirs by centimetres, so it breaks the cycle with every right loop near it. Each scan match alone
cannot tell: the wrong place fits its scan as well as the right one (an earlier pass that never
saw what the later scan sees behind it fits it worse at the true place than somewhere else).

The largest set of mutually consistent loops is kept; PCM finds it as a maximum clique. Here the
graph of disagreements is sparse (most pairs are consistent or too far apart to tell), so the
loop with the most disagreements is held first, until none remain: the minimum vertex cover's
greedy approximation, which is the maximum clique's complement."""

from __future__ import annotations

import numpy as np

from .. import se2
from .verify import LoopCandidate


def cycle_errors(cands: list[LoopCandidate], poses: np.ndarray, travelled: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every pair of loops (i, j): how far (m) the cycle through both and the estimate misses
    its start, and the trajectory (m) along the two stretches of estimate in it. [n, n] each."""
    n = len(cands)
    a = np.array([c.node_a for c in cands], int)
    b = np.array([c.node_b for c in cands], int)
    z = np.array([c.delta for c in cands], float).reshape(n, 3)
    I, J = np.triu_indices(n, 1)
    # a_i -> a_j -> b_j -> b_i in a_i's frame, against loop i's own b_i in a_i's frame
    cycle = se2.compose(se2.compose(se2.between(poses[a[I]], poses[a[J]]), z[J]), se2.between(poses[b[J]], poses[b[I]]))
    miss = np.hypot(*(se2.between(z[I], cycle)[:, :2]).T)
    along = np.abs(travelled[a[I]] - travelled[a[J]]) + np.abs(travelled[b[I]] - travelled[b[J]])
    E, L = np.zeros((n, n)), np.zeros((n, n))
    E[I, J] = E[J, I] = miss
    L[I, J] = L[J, I] = along
    return E, L


def inconsistent_loops(cands: list[LoopCandidate], poses: np.ndarray, travelled: np.ndarray, floor_m: float,
                       per_m: float) -> dict[int, str]:
    """The loops of `cands` to hold for review, by index, with the reason: a pair disagrees when
    its cycle misses by more than `floor_m` + `per_m` x the estimate's trajectory in it."""
    if len(cands) < 2:
        return {}
    E, L = cycle_errors(cands, poses, travelled)
    conflict = E > floor_m + per_m * L
    np.fill_diagonal(conflict, False)
    alive = np.ones(len(cands), bool)
    held: dict[int, str] = {}
    correction = np.array([c.correction for c in cands])
    while True:
        degree = (conflict & alive[None, :]).sum(1) * alive
        if degree.max() == 0:
            return held
        # the most disagreements first; between equals, the loop that moves its node further
        worst = int(np.lexsort((-correction, -degree))[0])
        others = np.flatnonzero(conflict[worst] & alive)
        alive[worst] = False
        near = others[np.argsort(E[worst, others])][:3]
        held[worst] = (f"it disagrees with {len(others)} other loop{'s' if len(others) > 1 else ''} by "
                       f"{E[worst, others].min():.2f}-{E[worst, others].max():.2f} m (nodes "
                       + ", ".join(f"{cands[k].node_a}-{cands[k].node_b}" for k in near)
                       + (", ..." if len(others) > 3 else "") + ")")
