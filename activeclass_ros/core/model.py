"""The hidden-model MDP (HMMDP) and the classification task (paper Sections 2.2 and 3).

An :class:`HMMDP` is a finite family of MDPs ``M_i`` that share states ``S``, the initial
state ``s_hat``, actions ``A`` and the cost ``C(s, a)``; each model has a prior ``b_hat(i)``,
a value for every attribute (``C = C_1 x ... x C_m``) and its own transition function
``T_i(s, a, s')``.  The state is observed; optionally an extra observation ``z`` is emitted
after each step with probability ``O_i(z | s')`` (absent: the state is the whole observation).

Transitions are stored sparsely, as one CSR table over the rows ``r = a * |S| + s``: row ``r``
lists the successors ``s'`` that *any* model reaches with positive probability, and one
probability per model.  A grid world with thousands of cells and a handful of moves per
cell therefore costs ``O(|A| |S| k |M|)`` memory, not ``O(|A| |S|^2 |M|)``.

A :class:`Task` is the specification (4)-(6) of the paper: the attribute of interest, a
threshold ``lambda_v`` per value, ``B_safe`` (unsafe states and bounds on the belief mass of
attribute values), the step bound ``H`` and the cost bound ``D``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

#: Absolute tolerance of the goal test ``sum_v b >= lambda_v`` and of the belief bounds.
#: The paper's one-step example lands exactly on ``b(1) = 0.8 = lambda_1`` (Fig. 4, q4):
#: the test is non-strict and forgives round-off of this size.
THRESHOLD_TOLERANCE = 1e-12


class ModelError(ValueError):
    """A model or task that violates the definitions of Sections 2-3 (one readable line)."""


@dataclass(frozen=True)
class BeliefBound:
    """A privacy/safety constraint on the belief: ``lower <= sum_{C_attr(i)=value} b(i) <= upper``."""

    attribute: str
    value: str
    lower: float = 0.0
    upper: float = 1.0


@dataclass(frozen=True)
class Task:
    """What to classify and under which constraints (paper eqs. (4)-(6))."""

    attribute: str
    thresholds: dict[str, float]
    horizon: int
    cost_bound: float = math.inf
    unsafe_states: frozenset[str] = frozenset()
    belief_bounds: tuple[BeliefBound, ...] = ()

    def replace(self, **changes) -> "Task":
        """A copy with some fields changed (``None`` values are ignored)."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})


@dataclass(frozen=True)
class SuccessorTable:
    """Sparse transition function of all models at once.

    For row ``r = a * n_states + s`` the successors are ``next_state[indptr[r]:indptr[r+1]]``
    and model ``i`` moves there with probability ``prob[i, indptr[r]:indptr[r+1]]``.
    """

    indptr: np.ndarray  # (A*S + 1,) int64
    next_state: np.ndarray  # (nnz,) int64
    prob: np.ndarray  # (M, nnz) float64

    def row(self, state: int, action: int, n_states: int) -> slice:
        r = action * n_states + state
        return slice(int(self.indptr[r]), int(self.indptr[r + 1]))

    @cached_property
    def padded(self) -> tuple[np.ndarray, np.ndarray]:
        """Dense ``(rows, K)`` successor states and ``(rows, M, K)`` probabilities, zero-padded.

        Used to expand a whole layer of belief nodes with one numpy gather.
        """
        lengths = np.diff(self.indptr)
        width = max(int(lengths.max(initial=0)), 1)
        rows = len(lengths)
        next_state = np.zeros((rows, width), dtype=np.int64)
        prob = np.zeros((rows, self.prob.shape[0], width))
        row_of = np.repeat(np.arange(rows), lengths)
        col_of = np.arange(len(self.next_state)) - self.indptr[row_of]
        next_state[row_of, col_of] = self.next_state
        prob[row_of, :, col_of] = self.prob.T
        return next_state, prob


@dataclass(frozen=True)
class HMMDP:
    """A hidden-model MDP: models ``M_i`` over shared states, actions and costs (Sec. 2.2)."""

    name: str
    states: tuple[str, ...]
    actions: tuple[str, ...]
    initial_state: int
    costs: np.ndarray  # (S, A), C(s, a) >= 0, shared by all models
    attributes: tuple[str, ...]
    model_names: tuple[str, ...]
    priors: np.ndarray  # (M,), b_hat(i)
    model_values: tuple[dict[str, str], ...]  # per model: attribute -> value
    transitions: SuccessorTable
    observations: tuple[str, ...] = ()  # Z; empty: the state is the whole observation
    observation_prob: np.ndarray | None = None  # (M, S, Z), O_i(z | s')
    metadata: dict = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    @property
    def n_models(self) -> int:
        return len(self.model_names)

    @cached_property
    def state_index(self) -> dict[str, int]:
        return {s: i for i, s in enumerate(self.states)}

    @cached_property
    def observation_index(self) -> dict[str, int]:
        return {z: i for i, z in enumerate(self.observations)}

    def attribute_values(self, attribute: str) -> tuple[str, ...]:
        """The values of ``attribute`` that some model takes, in first-seen order."""
        return tuple(dict.fromkeys(v[attribute] for v in self.model_values))

    def transition_matrix(self, model: int, action: int) -> np.ndarray:
        """Dense ``T_model(., action, .)`` (for reports and tests; planners use the sparse table)."""
        dense = np.zeros((self.n_states, self.n_states))
        for s in range(self.n_states):
            row = self.transitions.row(s, action, self.n_states)
            dense[s, self.transitions.next_state[row]] = self.transitions.prob[model, row]
        return dense


def validate_task(model: HMMDP, task: Task) -> None:
    """Raise :class:`ModelError` unless ``task`` is well defined on ``model``."""
    if task.attribute not in model.attributes:
        raise ModelError(f"task.attribute: unknown attribute {task.attribute!r}")
    values = model.attribute_values(task.attribute)
    for value, threshold in task.thresholds.items():
        if value not in values:
            raise ModelError(f"task.thresholds: unknown value {value!r} of attribute {task.attribute!r}")
        if not (isinstance(threshold, (int, float)) and 0.5 < threshold <= 1.0):
            raise ModelError(f"task.thresholds.{value}: {threshold!r} is outside (0.5, 1]")
    if not task.thresholds:
        raise ModelError("task.thresholds: at least one value needs a threshold")
    if isinstance(task.horizon, bool) or not isinstance(task.horizon, int) or task.horizon < 0:
        raise ModelError(f"task.horizon: {task.horizon!r} is not a non-negative integer")
    if not (isinstance(task.cost_bound, (int, float)) and task.cost_bound >= 0):
        raise ModelError(f"task.cost_bound: {task.cost_bound!r} is not a non-negative number")
    for s in task.unsafe_states:
        if s not in model.state_index:
            raise ModelError(f"task.unsafe_states: unknown state {s!r}")
    for k, bound in enumerate(task.belief_bounds):
        where = f"task.belief_bounds[{k}]"
        if bound.attribute not in model.attributes:
            raise ModelError(f"{where}.attribute: unknown attribute {bound.attribute!r}")
        if bound.value not in model.attribute_values(bound.attribute):
            raise ModelError(f"{where}.value: unknown value {bound.value!r} of {bound.attribute!r}")
        if not (0.0 <= bound.lower <= bound.upper <= 1.0):
            raise ModelError(f"{where}: need 0 <= lower <= upper <= 1, got {bound.lower}, {bound.upper}")
