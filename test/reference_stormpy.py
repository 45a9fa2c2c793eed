"""Independent reference for the exact solver: a plain tree unfolding checked by stormpy.

:func:`unfold_tree` builds the belief MDP of Section 2.2 straight from the HMMDP arrays, as a
*tree*: every path gets its own nodes, so nothing is merged and no rounding rule is involved
(it shares no code with ``exact.py``, ``node_merge.py`` or ``expand()``).  A tree node is
``(s, b, e)`` at depth ``k`` (``k`` actions taken); its children under action ``a`` are the
pairs ``(s', z)`` with positive probability ``sum_i b(i) T_i(s, a, s') O_i(z | s')`` (eq. (1)),
with posterior eq. (2) and cost ``e + C(s, a)`` (eq. (3)).

Encoding of the two bounds, as in the paper's PRISM set-up (Section 4.1, eq. (7)):

* **cost bound D** -- the accumulated cost is part of the tree node, and action ``a`` is
  offered at ``(s, b, e)`` only if ``e + C(s, a) <= D`` (Algorithm 1, line 8); the cost needs
  no reward model.  Tests use costs that are exact binary fractions, so the comparison has no
  round-off slack here;
* **step bound H** -- nodes at depth ``H`` are not expanded and :func:`stormpy_pmax` checks
  ``Pmax=? [ !"unsafe" U<=H "goal" ]``.  Every tree path reaches a self-looping leaf within
  ``H`` transitions, so the bounded and the unbounded until agree; the bound mirrors eq. (7).

Leaves (goal, unsafe, depth ``H``, or no affordable action) get one self-loop.  The labels
are ``goal`` = safe and ``sum_{C_j(i)=v} b(i) >= lambda_v`` for some ``v`` (``G`` is a subset of
``B_safe``), ``unsafe`` = an unsafe state or a violated belief bound.  Both tests use the
documented tolerance :data:`~activeclass_ros.core.model.THRESHOLD_TOLERANCE`.

:func:`export_layers` turns *our* layered unfolding into a stormpy MDP with the same helper,
so the benchmark can time stormpy on the very graph the exact solver built.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import stormpy
from stormpy.datastructures import BitVector, SparseMatrixBuilder
from stormpy.models import SparseMdp, SparseModelComponents, StateLabeling

from activeclass_ros.core.model import HMMDP, THRESHOLD_TOLERANCE, Task
from activeclass_ros.core.outcome import Outcome

OPEN, GOAL, UNSAFE = 0, 1, 2


@dataclass
class Tree:
    """The tree-unfolded belief MDP: per-node arrays and one entry per (choice, child)."""

    state: np.ndarray  # (n,)
    belief: np.ndarray  # (n, M)
    cost: np.ndarray  # (n,)
    depth: np.ndarray  # (n,)
    status: np.ndarray  # (n,) OPEN / GOAL / UNSAFE
    choice_node: np.ndarray  # (c,) the node each choice belongs to (sorted)
    choice_action: np.ndarray  # (c,) its action
    entry_choice: np.ndarray  # (t,) the choice of each transition
    entry_child: np.ndarray  # (t,) its target node
    entry_prob: np.ndarray  # (t,) its probability, eq. (1)

    def __len__(self) -> int:
        return len(self.state)

    def q_values(self, values: np.ndarray) -> np.ndarray:
        """``sum_q' T(q, a, q') P(q')`` for every choice (the DP operand of Section 4.1)."""
        return np.bincount(self.entry_choice, weights=self.entry_prob * values[self.entry_child],
                           minlength=len(self.choice_node))


def dense_transitions(model: HMMDP) -> np.ndarray:
    """``T[i, a, s, s']`` for every model and action."""
    return np.array([[model.transition_matrix(i, a) for a in range(model.n_actions)]
                     for i in range(model.n_models)])


def classify(model: HMMDP, task: Task, states: np.ndarray, beliefs: np.ndarray) -> np.ndarray:
    """OPEN / GOAL / UNSAFE of each node, written from eqs. (4)-(6) without the core helpers."""
    unsafe = np.isin(states, [model.state_index[s] for s in task.unsafe_states])
    for bound in task.belief_bounds:
        members = np.array([v[bound.attribute] == bound.value for v in model.model_values])
        mass = beliefs[:, members].sum(axis=1)
        unsafe |= (mass < bound.lower - THRESHOLD_TOLERANCE) | (mass > bound.upper + THRESHOLD_TOLERANCE)
    goal = np.zeros(len(states), dtype=bool)
    for value, threshold in task.thresholds.items():
        members = np.array([v[task.attribute] == value for v in model.model_values])
        goal |= beliefs[:, members].sum(axis=1) >= threshold - THRESHOLD_TOLERANCE
    return np.where(unsafe, UNSAFE, np.where(goal, GOAL, OPEN))


def unfold_tree(model: HMMDP, task: Task) -> Tree:
    """Breadth-first tree unfolding from ``(s_hat, b_hat, 0)`` to depth ``H`` (no merging)."""
    transitions = dense_transitions(model)  # (M, A, S, S)
    observe = (np.ones((model.n_models, model.n_states, 1)) if model.observation_prob is None
               else model.observation_prob)  # (M, S, Z)
    state = np.array([model.initial_state])
    belief = model.priors[None, :].astype(float)
    cost = np.zeros(1)
    nodes = [(state, belief, cost, np.zeros(1, dtype=np.int64), classify(model, task, state, belief))]
    choices, entries = [], []
    first_id, n_choices = 0, 0
    for depth in range(1, task.horizon + 1):
        expand = np.flatnonzero(nodes[-1][4] == OPEN)
        parts = {"state": [], "belief": [], "cost": [], "prob": [], "parent": [], "action": []}
        for action in range(model.n_actions):
            new_cost = cost[expand] + model.costs[state[expand], action]
            affordable = new_cost <= task.cost_bound  # Algorithm 1, line 8
            parents = expand[affordable]
            # joint[k, i, s', z] = b_k(i) T_i(s_k, a, s') O_i(z | s')
            joint = (belief[parents, :, None, None]
                     * np.moveaxis(transitions[:, action, state[parents], :], 0, 1)[..., None] * observe[None])
            prob = joint.sum(axis=1)  # eq. (1)
            k, s_next, z = np.nonzero(prob > 0.0)
            parts["state"].append(s_next)
            parts["belief"].append(joint[k, :, s_next, z] / prob[k, s_next, z][:, None])  # eq. (2)
            parts["cost"].append(new_cost[affordable][k])  # eq. (3)
            parts["prob"].append(prob[k, s_next, z])
            parts["parent"].append(parents[k])
            parts["action"].append(np.full(len(k), action))
        child = {key: np.concatenate(value) for key, value in parts.items()}
        if len(child["state"]) == 0:
            break
        # children sorted by (parent, action): one choice per pair, children numbered in that order
        order = np.lexsort((child["action"], child["parent"]))
        child = {key: value[order] for key, value in child.items()}
        pairs, choice_of_child = np.unique(child["parent"] * model.n_actions + child["action"], return_inverse=True)
        next_id = first_id + len(state)
        choices.append((first_id + pairs // model.n_actions, pairs % model.n_actions))
        entries.append((n_choices + choice_of_child, next_id + np.arange(len(order)), child["prob"]))
        n_choices += len(pairs)
        state, belief, cost = child["state"], child["belief"], child["cost"]
        nodes.append((state, belief, cost, np.full(len(state), depth), classify(model, task, state, belief)))
        first_id = next_id

    def column(parts, i, dtype):
        return _concatenate([p[i] for p in parts], dtype)

    return Tree(state=column(nodes, 0, np.int64), belief=np.concatenate([n[1] for n in nodes]),
                cost=column(nodes, 2, float), depth=column(nodes, 3, np.int64), status=column(nodes, 4, np.int64),
                choice_node=column(choices, 0, np.int64), choice_action=column(choices, 1, np.int64),
                entry_choice=column(entries, 0, np.int64), entry_child=column(entries, 1, np.int64),
                entry_prob=column(entries, 2, float))


def build_sparse_mdp(n_states: int, choice_state: np.ndarray, entry_choice: np.ndarray,
                     entry_target: np.ndarray, entry_prob: np.ndarray,
                     goal: np.ndarray, unsafe: np.ndarray) -> SparseMdp:
    """A stormpy MDP: one row group per state, one row per choice; choiceless states self-loop.

    ``choice_state`` must be sorted; state 0 is the initial state.
    """
    loops = np.setdiff1d(np.arange(n_states), choice_state)
    row_state = np.concatenate([choice_state, loops])
    row_order = np.argsort(row_state, kind="stable")  # final row r is row_order[r] of the list
    row_of = np.empty(len(row_state), dtype=np.int64)
    row_of[row_order] = np.arange(len(row_state))
    rows = np.concatenate([row_of[entry_choice], row_of[len(choice_state) + np.arange(len(loops))]])
    cols = np.concatenate([entry_target, loops])
    vals = np.concatenate([entry_prob, np.ones(len(loops))])
    order = np.lexsort((cols, rows))
    group_start = np.searchsorted(row_state[row_order], np.arange(n_states))
    builder = SparseMatrixBuilder[float](rows=len(row_state), columns=n_states, entries=len(vals),
                                         force_dimensions=True, has_custom_row_grouping=True,
                                         row_groups=n_states)
    builder.add_next_values(rows[order].tolist(), cols[order].tolist(), vals[order].tolist(),
                            group_start.tolist())
    labeling = StateLabeling(n_states)
    for label, mask in (("init", np.arange(n_states) == 0), ("goal", goal), ("unsafe", unsafe)):
        labeling.add_label(label)
        labeling.set_states(label, BitVector(n_states, np.flatnonzero(mask).tolist()))
    return SparseMdp(SparseModelComponents(transition_matrix=builder.build(), state_labeling=labeling))


def stormpy_pmax(mdp: SparseMdp, horizon: int) -> np.ndarray:
    """``Pmax=? [ !"unsafe" U<=H "goal" ]`` at every state of ``mdp`` (stormpy's sparse engine)."""
    formula = stormpy.parse_properties(f'Pmax=? [ !"unsafe" U<={horizon} "goal" ]')[0]
    return np.array(stormpy.model_checking(mdp, formula).get_value_vector())


def tree_to_stormpy(tree: Tree) -> SparseMdp:
    return build_sparse_mdp(len(tree), tree.choice_node, tree.entry_choice, tree.entry_child,
                            tree.entry_prob, tree.status == GOAL, tree.status == UNSAFE)


def reference_values(model: HMMDP, task: Task) -> tuple[Tree, np.ndarray]:
    """The tree and ``P_max`` of every tree node (``values[0]`` is the root's, eq. (7))."""
    tree = unfold_tree(model, task)
    return tree, stormpy_pmax(tree_to_stormpy(tree), task.horizon)


def export_layers(layers, n_actions: int) -> SparseMdp:
    """Our layered unfolding (``exact.unfold``) as a stormpy MDP, one choice per (node, action)."""
    offsets = np.cumsum([0] + [len(layer) for layer in layers])
    choice_state, entry_choice, entry_target, entry_prob = [], [], [], []
    n_choices = 0
    for k, layer in enumerate(layers):
        if len(layer.edge_prob) == 0:
            continue
        pair = layer.edge_parent * n_actions + layer.edge_action
        unique_pairs, choice_of_edge = np.unique(pair, return_inverse=True)
        choice_state.append(offsets[k] + unique_pairs // n_actions)
        entry_choice.append(n_choices + choice_of_edge)
        entry_target.append(offsets[k + 1] + layer.edge_child)
        entry_prob.append(layer.edge_prob)
        n_choices += len(unique_pairs)
    status = np.concatenate([layer.outcome for layer in layers])
    return build_sparse_mdp(int(offsets[-1]), _concatenate(choice_state, np.int64),
                            _concatenate(entry_choice, np.int64), _concatenate(entry_target, np.int64),
                            _concatenate(entry_prob, float), status == Outcome.CLASSIFIED, status == Outcome.UNSAFE)


def _concatenate(parts: list, dtype) -> np.ndarray:
    """``np.concatenate`` that also accepts an empty list."""
    return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype=dtype)
