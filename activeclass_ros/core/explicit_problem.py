"""Belief MDP of an explicit :class:`~activeclass_ros.core.model.HMMDP` (eqs. (1)-(3)).

:meth:`ExplicitProblem.expand` is vectorised: the successors of ``n`` nodes under one action
come from one gather of the zero-padded successor table.  :meth:`ExplicitProblem.expand_layer`,
what the exact solver calls once per layer, runs the compiled kernel
:func:`~activeclass_ros.core.expansion_kernel.explicit_layer` on the CSR table instead: every
affordable action in one call, the same entries and floats as the numpy reference.
"""

from __future__ import annotations

import numpy as np

from .expansion_kernel import explicit_layer, explicit_open_successors, merged_buckets, merged_explicit_layer
from .model import HMMDP, Task, validate_task
from .problem import ClassificationProblem, Expansion, LayerExpansion, SuccessorLayer, _cost_slack


class ExplicitProblem(ClassificationProblem):
    """An HMMDP with a task: the input of every solver for model files."""

    def __init__(self, model: HMMDP, task: Task):
        validate_task(model, task)
        self.model = model
        self.name = model.name
        self.model_names = model.model_names
        self.model_values = model.model_values
        self.priors = model.priors
        self.action_names = model.actions
        self.initial_state = model.initial_state
        self._unsafe = np.zeros(model.n_states, dtype=bool)
        self._unsafe[[model.state_index[s] for s in task.unsafe_states]] = True
        self._state_costs = np.ascontiguousarray(model.costs, dtype=float)  # C(s, a), (S, A)
        observation_prob = model.observation_prob
        if observation_prob is None:
            observation_prob = np.zeros((model.n_models, model.n_states, 0))
        self._observation_prob = np.ascontiguousarray(observation_prob, dtype=float)
        super().__init__(task)

    def with_task(self, **changes) -> "ExplicitProblem":
        """The same model under a changed task (``horizon=``, ``cost_bound=``, ...)."""
        return ExplicitProblem(self.model, self.task.replace(**changes))

    def action_costs(self, states: np.ndarray) -> np.ndarray:
        return self._state_costs[states]

    def unsafe_states(self, states: np.ndarray) -> np.ndarray:
        return self._unsafe[states]

    def state_name(self, state: int) -> str:
        return self.model.states[state]

    def observation_name(self, observation: int) -> str:
        return "" if observation < 0 else self.model.observations[observation]

    def state_from_name(self, name: str) -> int:
        """Inverse of :meth:`state_name`; raises ``ValueError`` for a name that is not a state."""
        state = self.model.state_index.get(name)
        if state is None:
            raise ValueError(f"{name!r} is not a state of model {self.name!r}")
        return state

    def observation_from_name(self, name: str) -> int:
        """Inverse of :meth:`observation_name`; raises ``ValueError`` for an unknown name.

        ``""`` (no observation) gives -1 when the model has no observations; a model that
        emits one after every step rejects it.
        """
        if name == "":
            if self.model.observations:
                raise ValueError(f"model {self.name!r} emits an observation after every step; none given")
            return -1
        observation = self.model.observation_index.get(name)
        if observation is None:
            known = ", ".join(self.model.observations) or "none"
            raise ValueError(f"{name!r} is not an observation of model {self.name!r} (observations: {known})")
        return observation

    def expand(self, states: np.ndarray, beliefs: np.ndarray, action: int) -> Expansion:
        model = self.model
        pad_state, pad_prob = model.transitions.padded
        rows = action * model.n_states + np.asarray(states, dtype=np.int64)
        next_state = pad_state[rows]  # (n, K)
        joint = beliefs[:, :, None] * pad_prob[rows]  # (n, M, K): b(i) T_i(s, a, s')
        n, _, width = joint.shape
        if model.observation_prob is None:
            observation = np.full((n, width), -1, dtype=np.int64)
        else:
            n_obs = len(model.observations)
            # O_i(z | s') for every successor: (M, n, K, Z) -> (n, M, K, Z)
            obs = np.moveaxis(model.observation_prob[:, next_state, :], 0, 1)
            joint = (joint[..., None] * obs).reshape(n, -1, width * n_obs)
            next_state = np.repeat(next_state, n_obs, axis=1)
            observation = np.tile(np.arange(n_obs, dtype=np.int64), (n, width))
        prob = joint.sum(axis=1)  # eq. (1), (n, K')
        parent, column = np.nonzero(prob > 0.0)
        p = prob[parent, column]
        return Expansion(
            parent=parent,
            prob=p,
            next_state=next_state[parent, column],
            observation=observation[parent, column],
            next_belief=joint[parent, :, column] / p[:, None],  # eq. (2)
        )

    def expand_layer(self, states: np.ndarray, beliefs: np.ndarray, costs: np.ndarray,
                     compiled: bool = True) -> LayerExpansion:
        """:meth:`ClassificationProblem.expand_layer` in one compiled call (the numpy reference
        when ``compiled`` is false)."""
        if not compiled:
            return super().expand_layer(states, beliefs, costs)
        states = np.asarray(states, dtype=np.int64)
        return LayerExpansion(*explicit_layer(
            states, np.ascontiguousarray(beliefs, dtype=float), np.asarray(costs, dtype=float),
            self._state_costs[states], *self._layer_tables()))

    def _layer_tables(self) -> tuple:
        """The cost limit and the model's tables, as :func:`~activeclass_ros.core.expansion_kernel.explicit_layer`
        takes them after the nodes: limit, CSR transitions, ``O_i(z | s')`` (``Z = 0`` without
        observations) and the number of states."""
        table = self.model.transitions
        return (float(self.cost_bound + _cost_slack(self.cost_bound)), table.indptr, table.next_state, table.prob,
                self._observation_prob, self.model.n_states)

    def successor_layer(self, states: np.ndarray, beliefs: np.ndarray, costs: np.ndarray, outcome: np.ndarray,
                        step: int, compiled: bool = True) -> SuccessorLayer:
        """:meth:`ClassificationProblem.successor_layer` in two compiled calls and the merge
        (:func:`~activeclass_ros.core.expansion_kernel.explicit_open_successors`,
        :func:`~activeclass_ros.core.expansion_kernel.merged_buckets`,
        :func:`~activeclass_ros.core.expansion_kernel.merged_explicit_layer`): the same layer as
        the generic composition, which ``compiled=False`` runs with the numpy references.

        It reads ``C(s, a)`` and the unsafe states from the model's arrays, which
        :meth:`action_costs` and :meth:`unsafe_states` return.
        """
        if not compiled:
            return super().successor_layer(states, beliefs, costs, outcome, step, compiled=False)
        (parent, action, prob, child_state, child_belief, child_cost,
         starts, order, scaled, others) = explicit_open_successors(
            np.asarray(states, dtype=np.int64), np.ascontiguousarray(beliefs, dtype=float),
            np.asarray(costs, dtype=float), outcome, self._state_costs, *self._layer_tables())
        forest = merged_buckets(starts, scaled, others)
        return SuccessorLayer(parent, action, prob, *merged_explicit_layer(
            forest, order, child_state, child_belief, child_cost, self._unsafe, self._state_costs, step,
            *self._outcome_rule()))

    def likelihood(self, state: int, action: int, next_state: int, observation: int) -> np.ndarray:
        model = self.model
        row = model.transitions.row(state, action, model.n_states)
        hits = np.flatnonzero(model.transitions.next_state[row] == next_state)
        if len(hits) == 0:
            return np.zeros(model.n_models)
        like = model.transitions.prob[:, row.start + int(hits[0])].copy()
        if model.observation_prob is not None:
            if observation < 0:
                raise ValueError("this model emits an observation after every step; none was given")
            like *= model.observation_prob[:, next_state, observation]
        return like

    def sample_world(self, state: int, model: int, action: int, rng: np.random.Generator) -> tuple[int, int]:
        hmmdp = self.model
        row = hmmdp.transitions.row(state, action, hmmdp.n_states)
        p = hmmdp.transitions.prob[model, row]
        next_state = int(hmmdp.transitions.next_state[row][rng.choice(len(p), p=p / p.sum())])
        if hmmdp.observation_prob is None:
            return next_state, -1
        o = hmmdp.observation_prob[model, next_state]
        return next_state, int(rng.choice(len(o), p=o / o.sum()))
