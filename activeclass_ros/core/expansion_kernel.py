"""Compiled belief expansion: the successors of a whole layer (eqs. (1)-(3)) and the merge rule.

Two numba kernels that the exact unfolding (:func:`~activeclass_ros.core.exact.unfold`) runs
once per layer instead of one numpy call per action and a sort-based merge:

* :func:`explicit_layer` enumerates, for every open node and every affordable action
  (``e + C(s, a) <= D``, Algorithm 1 line 8), the successors of an explicit HMMDP from its CSR
  transition table: probability ``sum_i b(i) T_i(s, a, s') O_i(z | s')`` (eq. (1)), posterior
  ``b(i) T_i O_i / P`` (eq. (2)) and cost ``e + C(s, a)`` (eq. (3)); zero-probability
  successors are pruned.  Entries come action by action, parent by parent, successor by
  successor, observation by observation, and every sum is taken in model order -- the order
  and the arithmetic of :meth:`ExplicitProblem.expand <activeclass_ros.core.explicit_problem.
  ExplicitProblem.expand>` driven by the numpy loop of
  :meth:`~activeclass_ros.core.problem.ClassificationProblem.expand_layer`, so both give the
  same floats bit for bit (``test_exact.py``);
* :func:`merge_layer` is :func:`~activeclass_ros.core.node_merge.merge_labels` with hash
  tables: on each of the ``d + 1`` offset grids of :func:`~activeclass_ros.core.node_merge.
  grid_cells` a node is united with the first node of its cell (union-find, the smaller index
  is the root), which gives the same connected components, the same representatives (the
  lowest index) and the same numbering.
"""

from __future__ import annotations

import numpy as np

from .kernels import njit
from .node_merge import MERGE_RESOLUTION

#: Hash multiplier of the cell keys (the splitmix64 constant of :mod:`~activeclass_ros.core.node_merge`).
_MIX = np.uint64(0x9E3779B97F4A7C15)


@njit(cache=True)
def explicit_layer(states, beliefs, costs, step_costs, cost_limit, indptr, next_state, prob, observation_prob,
                   n_states):
    """Successors of the nodes ``(states[k], beliefs[k], costs[k])`` under every affordable action.

    ``step_costs`` is ``C(s, a)`` of each node, ``(n, A)``; ``observation_prob`` is ``O_i(z | s')``,
    ``(M, S, Z)``, with ``Z = 0`` for a model without observations (then ``observation`` is -1).
    Returns ``(parent, action, prob, child_state, observation, child_belief, child_cost)``.
    """
    n, n_actions = step_costs.shape
    n_models = beliefs.shape[1]
    n_obs = observation_prob.shape[2]
    per_successor = max(n_obs, 1)
    bound = 0  # entries before pruning: sizes the outputs
    for a in range(n_actions):
        for k in range(n):
            if costs[k] + step_costs[k, a] <= cost_limit:
                row = a * n_states + states[k]
                bound += (indptr[row + 1] - indptr[row]) * per_successor
    out_parent = np.empty(bound, dtype=np.int64)
    out_action = np.empty(bound, dtype=np.int64)
    out_prob = np.empty(bound)
    out_state = np.empty(bound, dtype=np.int64)
    out_obs = np.empty(bound, dtype=np.int64)
    out_belief = np.empty((bound, n_models))
    out_cost = np.empty(bound)
    joint = np.empty(n_models)
    m = 0
    for a in range(n_actions):
        for k in range(n):
            cost = costs[k] + step_costs[k, a]
            if cost > cost_limit:
                continue
            row = a * n_states + states[k]
            for e in range(indptr[row], indptr[row + 1]):
                s_next = next_state[e]
                for z in range(per_successor):
                    total = 0.0
                    for i in range(n_models):
                        joint[i] = beliefs[k, i] * prob[i, e]  # b(i) T_i(s, a, s')
                        if n_obs > 0:
                            joint[i] *= observation_prob[i, s_next, z]  # ... O_i(z | s')
                        total += joint[i]  # eq. (1)
                    if total > 0.0:
                        out_parent[m], out_action[m], out_prob[m] = k, a, total
                        out_state[m], out_obs[m], out_cost[m] = s_next, z if n_obs > 0 else -1, cost
                        for i in range(n_models):
                            out_belief[m, i] = joint[i] / total  # eq. (2)
                        m += 1
    return (out_parent[:m], out_action[:m], out_prob[:m], out_state[:m], out_obs[:m], out_belief[:m],
            out_cost[:m])


@njit(cache=True)
def _cell(coords, k, c, offset):
    """Cell of coordinate ``c`` of node ``k`` on the grid shifted by ``offset`` (as :func:`grid_cells`)."""
    return np.int64(np.floor(coords[k, c] / MERGE_RESOLUTION + offset))


@njit(cache=True)
def _same_cell(exact, coords, k, r, offset):
    for c in range(exact.shape[1]):
        if exact[k, c] != exact[r, c]:
            return False
    for c in range(coords.shape[1]):
        if _cell(coords, k, c, offset) != _cell(coords, r, c, offset):
            return False
    return True


@njit(cache=True)
def _root(parent, k):
    while parent[k] != k:
        parent[k] = parent[parent[k]]  # path halving
        k = parent[k]
    return k


@njit(cache=True)
def merge_layer(exact, coords):
    """Group equal nodes: :func:`~activeclass_ros.core.node_merge.merge_labels` by hashing.

    ``exact`` holds the columns compared exactly (``(n, e)`` int64), ``coords`` the cost and the
    first ``|M| - 1`` belief entries (``(n, d)``).  Returns ``(inverse, first)`` as ``merge_labels``.
    """
    n, d = coords.shape
    grids = d + 1
    parent = np.arange(n)
    size = 1
    while size < 2 * n:
        size *= 2
    mask = np.uint64(size - 1)
    table = np.empty(size, dtype=np.int64)
    for j in range(grids):
        offset = j / grids
        table[:] = -1
        for k in range(n):
            h = np.uint64(0)
            for c in range(exact.shape[1]):
                h = (h ^ np.uint64(exact[k, c])) * _MIX
            for c in range(d):
                h = (h ^ np.uint64(_cell(coords, k, c, offset))) * _MIX
            slot = (h ^ (h >> np.uint64(31))) & mask
            while True:
                r = table[slot]
                if r < 0:
                    table[slot] = k
                    break
                if _same_cell(exact, coords, k, r, offset):  # same cell: one node (union, the smaller root wins)
                    a, b = _root(parent, k), _root(parent, r)
                    if a < b:
                        parent[b] = a
                    elif b < a:
                        parent[a] = b
                    break
                slot = (slot + np.uint64(1)) & mask
    inverse = np.empty(n, dtype=np.int64)
    first = np.empty(n, dtype=np.int64)
    groups = 0
    for k in range(n):  # roots are the smallest members: groups numbered in order of their root
        r = _root(parent, k)
        if r == k:
            first[groups] = k
            inverse[k] = groups
            groups += 1
        else:
            inverse[k] = inverse[r]
    return inverse, first[:groups]
