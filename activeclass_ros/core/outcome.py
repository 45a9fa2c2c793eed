"""How a belief node ends an episode: the one outcome rule and its one encoding.

A node ``(s, b, e, k)`` of the belief MDP (paper Section 2.2) is *terminal* for the first
reason that holds, in this order:

1. ``UNSAFE`` -- the node is outside ``B_safe`` (the state is unsafe or a belief bound is
   violated).  Safety is tested before the goal since ``G`` is a subset of ``B_safe``;
2. ``CLASSIFIED`` -- the node is in the goal ``G``: ``sum_{C_j(i)=v} b(i) >= lambda_v`` for
   some value ``v`` (non-strict, with :data:`~activeclass_ros.core.model.THRESHOLD_TOLERANCE`);
3. ``HORIZON_REACHED`` -- no step is left (``k >= H``);
4. ``COST_EXHAUSTED`` -- no action fits the cost bound (``e + C(s, a) > D`` for every ``a``).

Otherwise it is ``OPEN``: plan.  The value of a terminal node is 1 if ``CLASSIFIED`` else 0
(Algorithm 1).  :meth:`ClassificationProblem.outcomes
<activeclass_ros.core.problem.ClassificationProblem.outcomes>` applies the rule to many
nodes at once; every planner, the belief graph, the exact solver, the online tracker and the
evaluation call it.  The compiled kernels store and compare the integer values of
:class:`Outcome` (the ``*_CODE`` constants below: numba folds them as compile-time ints).

Three more members describe a *target episode* online, never a node: ``TIMEOUT`` (no decision
arrived in time), ``ABORTED`` (the episode was cut short, for example because the
simulator restarted) and ``MODEL_MISMATCH`` (position mode: the target's positions were impossible
under every model more often than ``mismatch_limit`` allows, ``docs/field.md``).  The ``outcome`` constants of ``activeclass_msgs/ClassificationDecision``
map to this enum in one place, :mod:`activeclass_ros.nodes.messages`.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from .jit import njit


class Outcome(IntEnum):
    """How a node (or a target episode) ended; ``OPEN`` while it goes on."""

    OPEN = 0
    CLASSIFIED = 1  # reached the goal G
    UNSAFE = 2  # left B_safe
    HORIZON_REACHED = 3  # k >= H
    COST_EXHAUSTED = 4  # no affordable action
    TIMEOUT = 5  # online only: no decision arrived
    ABORTED = 6  # online only: the episode was cut short
    MODEL_MISMATCH = 7  # online only (position mode): the target moved unlike every model too often

    @property
    def terminated(self) -> bool:
        """The episode reached a terminal node of its own accord (goal, unsafe, no affordable action),
        in Gymnasium's sense of ``terminated``."""
        return self in (Outcome.CLASSIFIED, Outcome.UNSAFE, Outcome.COST_EXHAUSTED)

    @property
    def truncated(self) -> bool:
        """The episode was cut off from outside its dynamics: the step bound ``H``, no decision in
        time, or aborted (Gymnasium's ``truncated``)."""
        return self in (Outcome.HORIZON_REACHED, Outcome.TIMEOUT, Outcome.ABORTED)

    @property
    def value_of_node(self) -> float:
        """The value of a terminal node with this outcome: 1 at the goal, else 0 (Algorithm 1)."""
        return 1.0 if self == Outcome.CLASSIFIED else 0.0


#: The ways an episode fails, in the order the rule tests them (then the online-only ones).
FAILURES: tuple[Outcome, ...] = (Outcome.UNSAFE, Outcome.HORIZON_REACHED, Outcome.COST_EXHAUSTED,
                                 Outcome.TIMEOUT, Outcome.ABORTED, Outcome.MODEL_MISMATCH)

#: One line per terminal outcome: why no planning happens at such a node.
REASONS = {
    Outcome.CLASSIFIED: "classified: the belief is already in the goal",
    Outcome.UNSAFE: "unsafe: the node is outside B_safe",
    Outcome.HORIZON_REACHED: "horizon reached: no step left",
    Outcome.COST_EXHAUSTED: "cost exhausted: no action fits the cost bound",
}

# Integer codes for the compiled kernels (numba treats module-level ints as constants).
OPEN_CODE = int(Outcome.OPEN)
GOAL_CODE = int(Outcome.CLASSIFIED)
UNSAFE_CODE = int(Outcome.UNSAFE)
HORIZON_CODE = int(Outcome.HORIZON_REACHED)
COST_CODE = int(Outcome.COST_EXHAUSTED)


@njit(cache=True)
def outcome_codes(unsafe_state, beliefs, costs, steps, step_costs, bound_matrix, bound_lower, bound_upper,
                  goal_matrix, goal_thresholds, tolerance, horizon, cost_limit):
    """The rule above for ``n`` nodes, compiled: the int8 :class:`Outcome` code of each.

    ``unsafe_state`` (n,) is whether the node's state is unsafe; ``beliefs`` (n, M); ``costs``
    and ``steps`` (n,); ``step_costs`` (n, A) is ``C(s, a)``.  A belief bound ``r`` holds when
    ``bound_lower[r] - tolerance <= sum_i bound_matrix[r, i] b(i) <= bound_upper[r] + tolerance``;
    the goal when ``sum_i goal_matrix[g, i] b(i) >= goal_thresholds[g] - tolerance`` for some
    ``g``; an action is affordable when ``e + C(s, a) <= cost_limit``.  The masses are summed
    over the models in index order, as ``np.einsum`` does for these shapes.
    """
    n, n_models = beliefs.shape
    out = np.empty(n, dtype=np.int8)
    for k in range(n):
        code = OPEN_CODE
        if unsafe_state[k]:
            code = UNSAFE_CODE
        else:
            for r in range(bound_matrix.shape[0]):
                mass = 0.0
                for i in range(n_models):
                    mass += beliefs[k, i] * bound_matrix[r, i]
                if mass < bound_lower[r] - tolerance or mass > bound_upper[r] + tolerance:
                    code = UNSAFE_CODE
                    break
        if code == OPEN_CODE:
            for g in range(goal_matrix.shape[0]):
                mass = 0.0
                for i in range(n_models):
                    mass += beliefs[k, i] * goal_matrix[g, i]
                if mass >= goal_thresholds[g] - tolerance:
                    code = GOAL_CODE
                    break
        if code == OPEN_CODE and steps[k] >= horizon:
            code = HORIZON_CODE
        if code == OPEN_CODE:
            code = COST_CODE
            for a in range(step_costs.shape[1]):
                if costs[k] + step_costs[k, a] <= cost_limit:
                    code = OPEN_CODE
                    break
        out[k] = code
    return out
