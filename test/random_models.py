"""Seeded random HMMDP model files for the solver-agreement and round-trip tests.

:func:`random_model_data` returns the decoded YAML mapping of a model file (the format of
``docs/model_format.md``); :func:`random_problem` loads it through the validating loader.
Every choice is drawn from ``numpy.random.default_rng(seed)``, so a seed names one model:

* 2-5 states, 2-3 actions, 2-4 models with random priors;
* sparse rows: each ``(s, a)`` has 1-3 successors, and a model may give some of them
  probability 0 (such transitions rule models out, eq. (2));
* costs are multiples of 0.5 (exact binary fractions, so cost sums carry no round-off);
* ``multi_attribute=True``: ``C = C1 x C2`` with ``C1 = {x, y}``, ``C2 = {p, q}`` (3 or 4 of
  the 4 combinations); the task classifies ``C1`` and may bound the belief in ``C2 = p``;
* thresholds lie above the prior mass of their value and belief bounds around it, so the
  initial node is open and safe;
* ``observations=True``: an extra observation ``z`` with random ``O_i(z | s')``;
* rows are written densely (lists) for even seeds and sparsely (mappings) for odd ones.
"""

from __future__ import annotations

import numpy as np

from activeclass_ros.core.explicit_problem import ExplicitProblem
from activeclass_ros.core.model_file import model_from_dict


def _distribution(rng: np.random.Generator, size: int, allow_zeros: bool) -> np.ndarray:
    """A random probability vector; with ``allow_zeros`` some entries may be exactly 0."""
    p = rng.dirichlet(np.ones(size))
    if allow_zeros and size > 1 and rng.random() < 0.4:
        p[rng.integers(size)] = 0.0
        p /= p.sum()
    return p


def _table(matrix: np.ndarray, rows: list[str], cols: list[str], dense: bool):
    """A row-stochastic matrix in the dense (list of lists) or sparse (mapping) file form."""
    if dense:
        return matrix.tolist()
    return {r: {cols[c]: float(matrix[i, c]) for c in np.flatnonzero(matrix[i])} for i, r in enumerate(rows)}


def random_model_data(seed: int, *, multi_attribute: bool = False, observations: bool = False,
                      max_horizon: int = 4) -> dict:
    """The model-file mapping of a random HMMDP and task (see the module docstring)."""
    rng = np.random.default_rng(seed)
    n_states, n_actions = int(rng.integers(2, 6)), int(rng.integers(2, 4))
    states = [f"s{k}" for k in range(n_states)]
    actions = [f"a{k}" for k in range(n_actions)]
    dense = seed % 2 == 0
    if multi_attribute:
        combos = [("x", "p"), ("x", "q"), ("y", "p"), ("y", "q")]
        keep = sorted(rng.choice(4, size=int(rng.integers(3, 5)), replace=False))
        if {combos[k][0] for k in keep} != {"x", "y"}:
            keep = [0, 2, 3]
        values = [{"C1": combos[k][0], "C2": combos[k][1]} for k in keep]
        attributes = ["C1", "C2"]
    else:
        n_models = int(rng.integers(2, 5))
        values = [{"class": f"c{k % 2}"} for k in range(n_models)]
        attributes = ["class"]
    n_models = len(values)
    support = {(a, s): rng.choice(n_states, size=int(rng.integers(1, min(3, n_states) + 1)), replace=False)
               for a in range(n_actions) for s in range(n_states)}
    priors = rng.dirichlet(np.full(n_models, 4.0))
    n_obs = int(rng.integers(2, 4)) if observations else 0
    models = []
    for i in range(n_models):
        transitions = {}
        for a, action in enumerate(actions):
            matrix = np.zeros((n_states, n_states))
            for s in range(n_states):
                succ = support[a, s]
                matrix[s, succ] = _distribution(rng, len(succ), allow_zeros=True)
            transitions[action] = _table(matrix, states, states, dense)
        entry = {"name": f"m{i}", "prior": float(priors[i]), "attributes": values[i], "transitions": transitions}
        if n_obs:
            obs = np.array([_distribution(rng, n_obs, allow_zeros=True) for _ in range(n_states)])
            entry["observations"] = _table(obs, states, [f"z{k}" for k in range(n_obs)], dense)
        models.append(entry)
    def prior_mass(attribute: str, value: str) -> float:
        return float(sum(p for p, v in zip(priors, values) if v[attribute] == value))

    goal_attribute = attributes[0]
    task = {  # thresholds above the prior mass, bounds around it: the root is open and safe
        "attribute": goal_attribute,
        "thresholds": {v: round(float(rng.uniform(max(0.55, prior_mass(goal_attribute, v) + 0.03), 0.99)), 2)
                       for v in dict.fromkeys(m[goal_attribute] for m in values)},
        "unsafe_states": [states[int(rng.integers(1, n_states))]] if rng.random() < 0.5 else [],
        "horizon": int(rng.integers(2, max_horizon + 1)),
        "cost_bound": None if rng.random() < 0.3 else float(rng.choice([1.0, 1.5, 2.0, 3.0])),
    }
    if multi_attribute and rng.random() < 0.7:
        mass = prior_mass("C2", "p")
        task["belief_bounds"] = [{"attribute": "C2", "value": "p", "min": round(mass / 2, 3),
                                  "max": round((1 + mass) / 2, 3)}]
    data = {
        "name": f"random-{seed}",
        "states": states,
        "actions": actions,
        "initial_state": states[0],
        "costs": {s: {a: float(rng.choice([0.0, 0.5, 1.0, 1.5])) for a in actions} for s in states},
        "attributes": attributes,
        "models": models,
        "task": task,
    }
    if n_obs:
        data["observations"] = [f"z{k}" for k in range(n_obs)]
    return data


def random_problem(seed: int, **options) -> ExplicitProblem:
    """:func:`random_model_data` loaded and validated as a problem."""
    return ExplicitProblem(*model_from_dict(random_model_data(seed, **options)))


#: Random models (seed, options) whose optimum is neither 0 nor 1 (checked in test_ams.py).
RANDOM_CASES = [(0, {}), (2, {}), (4, {}), (9, {}), (1, {"observations": True}), (8, {"observations": True}),
                (0, {"multi_attribute": True}), (4, {"multi_attribute": True})]
