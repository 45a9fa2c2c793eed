"""The exact solver in plain Python, node by node: the readable reference of the compiled unfolding.

Algorithm 1 (cost-bounded unfolding) and the DP of Section 4.1 for an explicit HMMDP, written
with lists and dicts -- one loop iteration per node, action, successor and observation, and
the merge rule of :mod:`~activeclass_ros.core.node_merge` as a union-find over the cells of
the ``d + 1`` offset grids.  It computes every float with the same operations in the same
order as :func:`~activeclass_ros.core.expansion_kernel.explicit_layer` and
:func:`~activeclass_ros.core.expansion_kernel.merge_layer`, so its layers equal those of
:func:`~activeclass_ros.core.exact.solve_exact` bit for bit (``test_exact.py``); the outcome
of each node is the problem's one rule (:meth:`ClassificationProblem.outcomes`).  It is far
slower: ``benchmarks/bench_exact.py`` times it beside the compiled solver.
"""

from __future__ import annotations

import math

import numpy as np

from .explicit_problem import ExplicitProblem
from .node_merge import MERGE_RESOLUTION
from .outcome import Outcome
from .problem import _cost_slack


def solve_plain(problem: ExplicitProblem) -> tuple[float, list[list[tuple[int, tuple[float, ...], float]]]]:
    """``(P_max from the root, the layers of distinct nodes (s, b, e))``."""
    model = problem.model
    table = model.transitions
    indptr, next_state = table.indptr.tolist(), table.next_state.tolist()
    prob = table.prob.T.tolist()  # prob[entry][i] = T_i(s, a, s')
    observation = None if model.observation_prob is None else model.observation_prob.tolist()  # [i][s'][z]
    costs = model.costs.tolist()
    limit = problem.cost_bound + _cost_slack(problem.cost_bound)
    n_models, n_states = problem.n_models, model.n_states
    root = problem.root()
    layers = [[(root.state, tuple(root.belief.tolist()), root.cost)]]
    outcomes = [_outcomes(problem, layers[0], 0)]
    edges = []  # per layer: (parent, action, probability, child)
    for step in range(1, problem.horizon + 1):
        children, layer_edges = [], []
        for a in range(problem.n_actions):  # action by action, parent by parent (Algorithm 1, lines 6-13)
            for k, (state, belief, cost) in enumerate(layers[-1]):
                new_cost = cost + costs[state][a]
                if outcomes[-1][k] != Outcome.OPEN or new_cost > limit:
                    continue
                row = a * n_states + state
                for e in range(indptr[row], indptr[row + 1]):
                    s_next = next_state[e]
                    for z in range(1 if observation is None else len(observation[0][s_next])):
                        joint = [belief[i] * prob[e][i] for i in range(n_models)]  # b(i) T_i(s, a, s')
                        if observation is not None:
                            joint = [joint[i] * observation[i][s_next][z] for i in range(n_models)]
                        total = 0.0
                        for value in joint:
                            total += value  # eq. (1)
                        if total > 0.0:
                            layer_edges.append((k, a, total, len(children)))
                            children.append((s_next, tuple(v / total for v in joint), new_cost))  # eq. (2), (3)
        if not children:
            break
        group, first = _merge(children)
        layers.append([children[g] for g in first])
        edges.append([(k, a, p, group[c]) for k, a, p, c in layer_edges])
        outcomes.append(_outcomes(problem, layers[-1], step))
    value = [1.0 if o == Outcome.CLASSIFIED else 0.0 for o in outcomes[-1]]
    for depth in range(len(edges) - 1, -1, -1):  # the DP of Section 4.1, backwards
        q: dict[tuple[int, int], float] = {}
        for k, a, p, child in edges[depth]:
            q[k, a] = q.get((k, a), 0.0) + p * value[child]
        best = [1.0 if o == Outcome.CLASSIFIED else 0.0 for o in outcomes[depth]]
        for k in range(len(best)):
            if outcomes[depth][k] == Outcome.OPEN:
                actions = [q[k, a] for a in range(problem.n_actions) if (k, a) in q]
                best[k] = max(actions) if actions else 0.0
        value = best
    return value[0], layers


def _outcomes(problem: ExplicitProblem, layer, step: int) -> list[Outcome]:
    states = np.array([s for s, _, _ in layer])
    beliefs = np.array([b for _, b, _ in layer])
    costs = np.array([e for _, _, e in layer])
    return [Outcome(int(o)) for o in problem.outcomes(states, beliefs, costs, step)]


def _merge(nodes) -> tuple[list[int], list[int]]:
    """Equal nodes (the rule of :func:`~activeclass_ros.core.node_merge.merge_labels`): a union-find
    over the cells of the offset grids; groups numbered in order of their smallest member."""
    parent = list(range(len(nodes)))

    def root(k: int) -> int:
        while parent[k] != k:
            k = parent[k]
        return k

    d = len(nodes[0][1])  # the cost and the first |M| - 1 belief entries
    for j in range(d + 1):
        first_in_cell: dict[tuple, int] = {}
        for k, (state, belief, cost) in enumerate(nodes):
            coords = (cost,) + belief[:-1]
            cell = (state,) + tuple(math.floor(x / MERGE_RESOLUTION + j / (d + 1)) for x in coords)
            other = first_in_cell.setdefault(cell, k)
            a, b = root(k), root(other)
            parent[max(a, b)] = min(a, b)
    roots = [root(k) for k in range(len(nodes))]
    first = [k for k in range(len(nodes)) if roots[k] == k]
    number = {g: n for n, g in enumerate(first)}
    return [number[r] for r in roots], first
