"""Model files: YAML <-> (:class:`HMMDP`, :class:`Task`), validated (format: ``docs/model_format.md``).

Every problem is reported as one :class:`~activeclass_ros.core.model.ModelError` line that
names the key, e.g. ``models[1].transitions.a2.s2: row sums to 0.9, not 1``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .model import HMMDP, BeliefBound, ModelError, SuccessorTable, Task, validate_task

#: Rows of transition and observation probabilities must sum to 1 within this tolerance.
ROW_TOLERANCE = 1e-9

_TOP_KEYS = {"name", "description", "states", "actions", "initial_state", "costs", "attributes",
             "observations", "models", "task", "metadata"}
_MODEL_KEYS = {"name", "prior", "attributes", "transitions", "observations"}
_TASK_KEYS = {"attribute", "thresholds", "unsafe_states", "belief_bounds", "horizon", "cost_bound"}


def load_model_file(path: str | Path) -> tuple[HMMDP, Task]:
    """Read and validate a model file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ModelError(f"{path}: cannot read ({err.strerror or err})") from None
    return parse_model_text(text, source=str(path))


#: PyYAML's safe loader on libyaml's parser where PyYAML was built with it (10x faster: 5 against
#: 47 ms for config/models/medical.yaml, most of a cold start's problem loading), else in Python.
SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _UniqueKeyLoader(SAFE_LOADER):
    """The safe loader, except that a key given twice in one mapping is an error (PyYAML keeps the last)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge" or not isinstance(key_node, yaml.ScalarNode):
                    continue
                key = self.construct_object(key_node)
                if key in seen:
                    raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
                seen.add(key)
        return super().construct_mapping(node, deep)


def parse_model_text(text: str, source: str = "<model>") -> tuple[HMMDP, Task]:
    """Parse YAML text (safe loader only, duplicate keys rejected) into a validated model and task."""
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ModelError(f"{source}: not valid YAML{where}: {getattr(err, 'problem', err)}") from None
    return model_from_dict(data)


def model_from_dict(data: Any) -> tuple[HMMDP, Task]:
    """Build a model and task from the decoded YAML mapping, validating every key."""
    if not isinstance(data, dict):
        raise ModelError("model file: the top level must be a mapping of keys (name, states, ...)")
    _no_unknown(data, _TOP_KEYS, "")
    states = _names(_need(data, "states", ""), "states")
    actions = _names(_need(data, "actions", ""), "actions")
    s_index = {s: i for i, s in enumerate(states)}
    a_index = {a: i for i, a in enumerate(actions)}
    initial = _need(data, "initial_state", "")
    if initial not in s_index:
        raise ModelError(f"initial_state: unknown state {initial!r}")
    costs = _costs(_need(data, "costs", ""), states, actions)
    attributes = _names(_need(data, "attributes", ""), "attributes")
    observations = _names(data["observations"], "observations") if data.get("observations") else ()

    raw_models = _need(data, "models", "")
    if not isinstance(raw_models, list) or not raw_models:
        raise ModelError("models: must be a non-empty list")
    names, priors, values, probs, obs_probs = [], [], [], [], []
    for k, raw in enumerate(raw_models):
        where = f"models[{k}]"
        if not isinstance(raw, dict):
            raise ModelError(f"{where}: must be a mapping")
        _no_unknown(raw, _MODEL_KEYS, where + ".")
        names.append(str(_need(raw, "name", where + ".")))
        priors.append(_probability(_need(raw, "prior", where + "."), f"{where}.prior"))
        values.append(_model_attributes(_need(raw, "attributes", where + "."), attributes, where))
        probs.append(_transitions(_need(raw, "transitions", where + "."), s_index, a_index, f"{where}.transitions"))
        if observations:
            obs = _need(raw, "observations", where + ".")
            obs_probs.append(_matrix(obs, s_index, {z: i for i, z in enumerate(observations)}, f"{where}.observations"))
        elif "observations" in raw:
            raise ModelError(f"{where}.observations: the file declares no top-level 'observations' list")
    if len(set(names)) != len(names):
        raise ModelError("models: model names must be unique")
    prior_sum = sum(priors)
    if abs(prior_sum - 1.0) > ROW_TOLERANCE:
        raise ModelError(f"models: priors sum to {prior_sum:.12g}, not 1")

    model = HMMDP(
        name=str(data.get("name", "model")),
        states=states,
        actions=actions,
        initial_state=s_index[initial],
        costs=costs,
        attributes=attributes,
        model_names=tuple(names),
        priors=np.array(priors, dtype=float),
        model_values=tuple(values),
        transitions=_successor_table(probs, len(states), len(actions)),
        observations=observations,
        observation_prob=np.stack(obs_probs) if observations else None,
        metadata=dict(data.get("metadata") or {}),
    )
    task = _task(_need(data, "task", ""), model)
    return model, task


def dump_model(model: HMMDP, task: Task) -> dict:
    """The model file mapping of ``(model, task)`` (sparse rows; round-trips through YAML)."""
    def sparse(matrix: np.ndarray, columns) -> dict:
        return {model.states[s]: {columns[c]: float(matrix[s, c]) for c in np.flatnonzero(matrix[s])}
                for s in range(model.n_states)}

    models = []
    for i, name in enumerate(model.model_names):
        entry = {
            "name": name,
            "prior": float(model.priors[i]),
            "attributes": dict(model.model_values[i]),
            "transitions": {a: sparse(model.transition_matrix(i, k), model.states)
                            for k, a in enumerate(model.actions)},
        }
        if model.observation_prob is not None:
            entry["observations"] = sparse(model.observation_prob[i], model.observations)
        models.append(entry)
    data = {
        "name": model.name,
        "states": list(model.states),
        "actions": list(model.actions),
        "initial_state": model.states[model.initial_state],
        "costs": {s: {a: float(model.costs[i, k]) for k, a in enumerate(model.actions)}
                  for i, s in enumerate(model.states)},
        "attributes": list(model.attributes),
    }
    if model.observations:
        data["observations"] = list(model.observations)
    data["models"] = models
    data["task"] = {
        "attribute": task.attribute,
        "thresholds": dict(task.thresholds),
        "unsafe_states": sorted(task.unsafe_states, key=model.state_index.get),
        "belief_bounds": [{"attribute": b.attribute, "value": b.value, "min": b.lower, "max": b.upper}
                          for b in task.belief_bounds],
        "horizon": task.horizon,
        "cost_bound": None if math.isinf(task.cost_bound) else task.cost_bound,
    }
    if model.metadata:
        data["metadata"] = model.metadata
    return data


def write_model_file(path: str | Path, model: HMMDP, task: Task) -> None:
    Path(path).write_text(yaml.safe_dump(dump_model(model, task), sort_keys=False, width=120))


# ---------------------------------------------------------------------------- helpers
def _need(mapping: dict, key: str, prefix: str) -> Any:
    if key not in mapping:
        raise ModelError(f"{prefix}{key}: missing")
    return mapping[key]


def _no_unknown(mapping: dict, allowed: set[str], prefix: str) -> None:
    unknown = sorted(str(k) for k in mapping if k not in allowed)
    if unknown:
        raise ModelError(f"{prefix}{unknown[0]}: unknown key (allowed: {', '.join(sorted(allowed))})")


def _names(raw: Any, key: str) -> tuple[str, ...]:
    if not isinstance(raw, list) or not raw:
        raise ModelError(f"{key}: must be a non-empty list of names")
    for k, x in enumerate(raw):
        if not isinstance(x, str):
            raise ModelError(f"{key}[{k}]: {x!r} is not a name (unquoted YAML reads yes/no/on/off as "
                             "booleans and digits as numbers: quote it)")
    names = tuple(raw)
    if len(set(names)) != len(names):
        raise ModelError(f"{key}: names must be unique")
    return names


def _number(raw: Any, where: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise ModelError(f"{where}: {raw!r} is not a number")
    if not math.isfinite(raw):
        raise ModelError(f"{where}: {raw!r} is not finite")
    return float(raw)


def _probability(raw: Any, where: str) -> float:
    value = _number(raw, where)
    if value < 0:
        raise ModelError(f"{where}: negative probability {value}")
    if value > 1 + ROW_TOLERANCE:
        raise ModelError(f"{where}: probability {value} exceeds 1")
    return value


def _costs(raw: Any, states: tuple[str, ...], actions: tuple[str, ...]) -> np.ndarray:
    table = _matrix(raw, {s: i for i, s in enumerate(states)}, {a: i for i, a in enumerate(actions)},
                    "costs", rows_are_distributions=False)
    if np.any(table < 0):
        s, a = np.argwhere(table < 0)[0]
        raise ModelError(f"costs.{states[s]}.{actions[a]}: negative cost {table[s, a]}")
    return table


def _matrix(raw: Any, rows: dict[str, int], cols: dict[str, int], where: str,
            rows_are_distributions: bool = True) -> np.ndarray:
    """A dense ``rows x cols`` table given densely (list of lists) or sparsely (mapping)."""
    r, c, x = _entries(raw, rows, cols, where, rows_are_distributions)
    out = np.zeros((len(rows), len(cols)))
    out[r, c] = x
    return out


def _entries(raw: Any, rows: dict[str, int], cols: dict[str, int], where: str,
             rows_are_distributions: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Non-zero ``(row, col, value)`` entries of a table, validated (rows sum to 1 if asked).

    Dense form: a list of rows in declared order. Sparse form: ``{row: {col: value}}`` with
    every row present. Sparse input never builds a dense matrix, so large grids stay cheap.
    """
    row_names = list(rows)
    col_names = list(cols)
    out_r, out_c, out_x = [], [], []
    if isinstance(raw, list):
        if len(raw) != len(rows):
            raise ModelError(f"{where}: has {len(raw)} rows, expected {len(rows)}")
        for r, row in enumerate(raw):
            if not isinstance(row, list) or len(row) != len(cols):
                got = len(row) if isinstance(row, list) else type(row).__name__
                raise ModelError(f"{where}.{row_names[r]}: ragged row ({got} entries, expected {len(cols)})")
            for c, x in enumerate(row):
                value = _cell(x, f"{where}.{row_names[r]}.{col_names[c]}", rows_are_distributions)
                if value != 0.0:
                    out_r.append(r), out_c.append(c), out_x.append(value)
    elif isinstance(raw, dict):
        for name, row in raw.items():
            if name not in rows:
                raise ModelError(f"{where}.{name}: unknown row name")
            if not isinstance(row, dict):
                raise ModelError(f"{where}.{name}: must map names to numbers")
            for col, x in row.items():
                if col not in cols:
                    raise ModelError(f"{where}.{name}.{col}: unknown name")
                value = _cell(x, f"{where}.{name}.{col}", rows_are_distributions)
                if value != 0.0:
                    out_r.append(rows[name]), out_c.append(cols[col]), out_x.append(value)
        missing = [n for n in row_names if n not in raw]
        if missing:
            raise ModelError(f"{where}.{missing[0]}: missing row")
    else:
        raise ModelError(f"{where}: must be a list of rows or a mapping")
    r = np.array(out_r, dtype=np.int64)
    x = np.array(out_x, dtype=float)
    if rows_are_distributions:
        sums = np.bincount(r, weights=x, minlength=len(rows))
        bad = np.flatnonzero(np.abs(sums - 1.0) > ROW_TOLERANCE)
        if len(bad):
            raise ModelError(f"{where}.{row_names[bad[0]]}: row sums to {sums[bad[0]]:.12g}, not 1")
    return r, np.array(out_c, dtype=np.int64), x


def _cell(x: Any, where: str, is_probability: bool) -> float:
    return _probability(x, where) if is_probability else _number(x, where)


def _transitions(raw: Any, s_index: dict, a_index: dict, where: str) -> dict[int, float]:
    """One model's transitions as ``{(a * |S| + s) * |S| + s': p}`` (validated)."""
    if not isinstance(raw, dict):
        raise ModelError(f"{where}: must map each action to a transition table")
    _exactly_keys(raw, tuple(a_index), where, "action")
    n = len(s_index)
    keys, values = [], []
    for a, k in a_index.items():
        r, c, x = _entries(raw[a], s_index, s_index, f"{where}.{a}")
        keys.append((k * n + r) * n + c)
        values.append(x)
    return dict(zip(np.concatenate(keys).tolist(), np.concatenate(values).tolist()))


def _successor_table(models: list[dict[int, float]], n_states: int, n_actions: int) -> SuccessorTable:
    """CSR table over rows ``a * |S| + s``; a row's support is the union over the models."""
    keys = np.unique(np.fromiter((k for m in models for k in m), dtype=np.int64))
    prob = np.array([[m.get(k, 0.0) for k in keys.tolist()] for m in models]).reshape(len(models), len(keys))
    rows, cols = np.divmod(keys, n_states)
    indptr = np.zeros(n_actions * n_states + 1, dtype=np.int64)
    np.add.at(indptr, rows + 1, 1)
    return SuccessorTable(np.cumsum(indptr), cols, prob)


def _model_attributes(raw: Any, attributes: tuple[str, ...], where: str) -> dict[str, str]:
    if not isinstance(raw, dict):
        raise ModelError(f"{where}.attributes: must map each attribute to a value")
    _exactly_keys(raw, attributes, f"{where}.attributes", "attribute", missing_word="value")
    return {a: str(raw[a]) for a in attributes}


def _exactly_keys(raw: dict, keys: tuple[str, ...], where: str, what: str, missing_word: str = "") -> None:
    """``raw`` has every one of ``keys`` and no other: else a :class:`ModelError` naming the first culprit."""
    for key in raw:
        if key not in keys:
            raise ModelError(f"{where}.{key}: unknown {what}")
    missing = [k for k in keys if k not in raw]
    if missing:
        raise ModelError(f"{where}.{missing[0]}: missing {missing_word or what}")


def _task(raw: Any, model: HMMDP) -> Task:
    if not isinstance(raw, dict):
        raise ModelError("task: must be a mapping")
    _no_unknown(raw, _TASK_KEYS, "task.")
    attribute = str(_need(raw, "attribute", "task."))
    thresholds = _need(raw, "thresholds", "task.")
    if not isinstance(thresholds, dict):
        raise ModelError("task.thresholds: must map attribute values to thresholds")
    thresholds = {str(k): (_number(v, f"task.thresholds.{k}")) for k, v in thresholds.items()}
    horizon = _need(raw, "horizon", "task.")
    if isinstance(horizon, bool) or not isinstance(horizon, int):
        raise ModelError(f"task.horizon: {horizon!r} is not an integer")
    cost_bound = raw.get("cost_bound")
    cost_bound = math.inf if cost_bound is None else _number(cost_bound, "task.cost_bound")
    unsafe = raw.get("unsafe_states") or []
    if not isinstance(unsafe, list):
        raise ModelError("task.unsafe_states: must be a list of state names")
    bounds = []
    for k, b in enumerate(raw.get("belief_bounds") or []):
        if not isinstance(b, dict):
            raise ModelError(f"task.belief_bounds[{k}]: must be a mapping")
        _no_unknown(b, {"attribute", "value", "min", "max"}, f"task.belief_bounds[{k}].")
        bounds.append(BeliefBound(
            attribute=str(_need(b, "attribute", f"task.belief_bounds[{k}].")),
            value=str(_need(b, "value", f"task.belief_bounds[{k}].")),
            lower=_number(b.get("min", 0.0), f"task.belief_bounds[{k}].min"),
            upper=_number(b.get("max", 1.0), f"task.belief_bounds[{k}].max"),
        ))
    task = Task(attribute=attribute, thresholds=thresholds, horizon=horizon, cost_bound=cost_bound,
                unsafe_states=frozenset(str(s) for s in unsafe), belief_bounds=tuple(bounds))
    validate_task(model, task)
    return task
