"""Class models from labelled tracks: the transition functions ``T_i(s, a, s')`` (Sec. 2.2) learnt
from data, with the report that says how far to trust them (``activeclass fit``,
``docs/model_format.md#fitted-models``).

**Tracks.** A track is the states of one target of known class at steps ``k, k+1, ...`` and the
action applied at every step but the last; each consecutive pair of rows is one transition
``(i, s, a, s')``.  :class:`TrackBuilder` checks rows one by one against the ``--like`` model
(names, labels, consecutive steps, the successors the model allows) and raises one
:class:`TrackError` line naming the file and line; :func:`read_track_csv` feeds it a CSV file.

**Estimator.** ``n_i(s, a, s')`` counts the transitions of class ``i``; ``N_i(s, a)`` their sum over
``s'``.  Each row ``T_i(s, a, .)`` has a Dirichlet prior over the ``K`` successors that the
``--like`` model allows there (any of its classes: the union support of its successor table),
of strength ``alpha`` (``--prior``) and mean the *pooled* row::

    m(s, a, s')     = (sum_j n_j(s, a, s') + 1) / (sum_j N_j(s, a) + K)
    T_i(s, a, s')   = (n_i(s, a, s') + alpha m(s, a, s')) / (N_i(s, a) + alpha)     (posterior mean)

A row that class ``i`` never visited is therefore the pooled row of all classes (uniform over
the ``K`` successors when no class visited it): no data, no evidence for or against ``i``
there.  A thin row is pulled towards the other classes instead of being made decisive: plain
maximum likelihood (``alpha = 0``) gives probability 0 to every successor a class was not
seen to take, and one such step then rules the class out in the belief update (eq. (2)).

**Class priors** stay the ``--like`` model's, or with ``fit_priors`` are the posterior mean
under a uniform Dirichlet: ``b_hat(i) = (tracks_i + 1) / (tracks + |M|)``.
Observation tables ``O_i(z | s')``, costs and the task are the ``--like`` model's.

**Report.** :func:`held_out_log_likelihood` (k-fold over tracks, the fitted model against the
``--like`` model) and :func:`bootstrap_values` (the exact ``mu*`` of Sec. 4.1 of models fitted
to tracks resampled with replacement).
"""

from __future__ import annotations

import csv
import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .exact import solve_exact
from .explicit_problem import ExplicitProblem
from .model import HMMDP, SuccessorTable, Task

#: The columns a track CSV file must have (others are ignored).
TRACK_COLUMNS = ("track_id", "label", "step", "state", "action")


class TrackError(ValueError):
    """A track that cannot be used: one line that names the file and line (or message)."""


@dataclass(frozen=True)
class Tracks:
    """Labelled transitions, as indices into the ``--like`` model's successor table."""

    label: np.ndarray        # (n,) class i of each transition
    entry: np.ndarray        # (n,) its entry (s, a, s') in the successor table
    track: np.ndarray        # (n,) its track
    track_label: np.ndarray  # (n_tracks,) the class of each track

    @property
    def n_tracks(self) -> int:
        return len(self.track_label)

    def __len__(self) -> int:
        return len(self.label)


class TrackBuilder:
    """Collects track rows checked against ``model``; :meth:`finish` gives the :class:`Tracks`.

    A track is named by ``(source, track_id)``: the same id in two files is two tracks.  Its
    rows come in step order (tracks may interleave); every error names the row's ``where``.
    """

    def __init__(self, model: HMMDP):
        self.model = model
        self._actions = {a: k for k, a in enumerate(model.actions)}
        self._labels = {m: i for i, m in enumerate(model.model_names)}
        self._open: dict[tuple[str, str], list] = {}  # key -> [track, label, step, state, action, where]
        self._track_label: list[int] = []
        self._transitions: list[tuple[int, int, int, int, int]] = []  # (track, label, state, action, next)
        self._where: list[str] = []  # the row of each transition's successor

    def add(self, where: str, source: str, track_id: str, label: str, step: int, state: str, action: str) -> None:
        """One row: ``state`` at ``step``, ``action`` applied there (``""`` on a track's last row)."""
        model = self.model
        if not track_id:
            raise TrackError(f"{where}: empty track_id")
        s = model.state_index.get(state)
        if s is None:
            raise TrackError(f"{where}: unknown state {state!r} (not a state of {model.name!r})")
        a = self._actions.get(action, -1)
        if action and a < 0:
            raise TrackError(f"{where}: unknown action {action!r} (actions of {model.name!r}: "
                             f"{', '.join(model.actions)})")
        i = self._labels.get(label)
        if i is None:
            raise TrackError(f"{where}: unknown label {label!r} (models of {model.name!r}: "
                             f"{', '.join(model.model_names)})")
        key = (source, track_id)
        last = self._open.get(key)
        if last is None:
            self._open[key] = [len(self._track_label), i, step, s, a, where]
            self._track_label.append(i)
            return
        track, last_label, last_step, last_state, last_action, last_where = last
        if i != last_label:
            raise TrackError(f"{where}: track {track_id!r} is labelled {label!r} here but "
                             f"{model.model_names[last_label]!r} at {last_where}")
        if step != last_step + 1:
            raise TrackError(f"{where}: track {track_id!r} has step {step} after step {last_step} ({last_where}); "
                             "steps must be consecutive and in order")
        if last_action < 0:
            raise TrackError(f"{last_where}: track {track_id!r} has no action at step {last_step} "
                             f"but goes on at {where}")
        self._transitions.append((track, i, last_state, last_action, s))
        self._where.append(where)
        last[2:] = [step, s, a, where]

    def finish(self) -> Tracks:
        """The tracks; :class:`TrackError` for a one-row track, an action on a last row, none at
        all, or a move the model does not allow."""
        model = self.model
        transitions_of = np.bincount(np.array([t[0] for t in self._transitions], dtype=np.int64),
                                     minlength=len(self._track_label))
        for (_, track_id), (track, _, step, _, action, where) in self._open.items():
            if transitions_of[track] == 0:
                raise TrackError(f"{where}: track {track_id!r} has one row (a track needs at least two)")
            if action >= 0:
                raise TrackError(f"{where}: track {track_id!r} ends at step {step} with action "
                                 f"{model.actions[action]!r} and no next row (leave the last row's action empty)")
        if not self._transitions:
            raise TrackError("no labelled transitions in the tracks given")
        track, label, state, action, next_state = np.array(self._transitions, dtype=np.int64).T
        table = model.transitions
        n = model.n_states
        keys = _entry_keys(table, n)
        order = np.argsort(keys, kind="stable")
        wanted = (action * n + state) * n + next_state
        position = np.minimum(np.searchsorted(keys[order], wanted), len(keys) - 1)
        entry = order[position]
        bad = np.flatnonzero(keys[entry] != wanted)
        if len(bad):
            k = int(bad[0])
            raise TrackError(f"{self._where[k]}: moves {model.states[state[k]]} -> {model.states[next_state[k]]} "
                             f"under {model.actions[action[k]]!r}, which {model.name!r} does not allow "
                             "(no class reaches it)")
        return Tracks(label, entry, track, np.array(self._track_label, dtype=np.int64))


def _entry_keys(table: SuccessorTable, n_states: int) -> np.ndarray:
    """``(a |S| + s) |S| + s'`` of every entry of the successor table."""
    return _row_of_entry(table) * n_states + table.next_state


def _row_of_entry(table: SuccessorTable) -> np.ndarray:
    return np.repeat(np.arange(len(table.indptr) - 1), np.diff(table.indptr))


def read_track_csv(path: str | Path, builder: TrackBuilder) -> None:
    """Feed the rows of a CSV file with the columns :data:`TRACK_COLUMNS` to ``builder``."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:
            reader = csv.reader(handle)
            header = next(reader, None)
            if header is None:
                raise TrackError(f"{path}: empty file (expected the header {','.join(TRACK_COLUMNS)})")
            header = [h.strip() for h in header]
            missing = [c for c in TRACK_COLUMNS if c not in header]
            if missing:
                raise TrackError(f"{path}:1: missing column {missing[0]!r} (the header needs {','.join(TRACK_COLUMNS)})")
            column = [header.index(c) for c in TRACK_COLUMNS]
            rows = 0
            for fields in reader:
                where = f"{path}:{reader.line_num}"
                if not fields:
                    continue
                if len(fields) != len(header):
                    raise TrackError(f"{where}: {len(fields)} fields, the header has {len(header)}")
                track_id, label, step, state, action = (fields[c].strip() for c in column)
                builder.add(where, str(path), track_id, label, _step(step, where), state, action)
                rows += 1
            if rows == 0:
                raise TrackError(f"{path}: no rows after the header")
    except UnicodeDecodeError as err:
        raise TrackError(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    except csv.Error as err:
        raise TrackError(f"{path}: not a CSV file ({err})") from None


def _step(text: str, where: str) -> int:
    try:
        step = int(text)
    except ValueError:
        raise TrackError(f"{where}: step {text!r} is not an integer") from None
    if step < 0:
        raise TrackError(f"{where}: step {step} is negative")
    return step


# ---------------------------------------------------------------------------- the estimator
def transition_counts(like: HMMDP, tracks: Tracks, weights: np.ndarray | None = None) -> np.ndarray:
    """``n_i(s, a, s')`` per successor-table entry, ``(M, nnz)``; ``weights`` per transition."""
    nnz = len(like.transitions.next_state)
    flat = np.bincount(tracks.label * nnz + tracks.entry, weights=weights, minlength=like.n_models * nnz)
    return flat.reshape(like.n_models, nnz)


def row_counts(like: HMMDP, counts: np.ndarray) -> np.ndarray:
    """``N_i(s, a)`` per row ``a |S| + s``, ``(M, A |S|)``."""
    rows = len(like.transitions.indptr) - 1
    row = _row_of_entry(like.transitions)
    flat = np.bincount((np.arange(like.n_models)[:, None] * rows + row).ravel(), weights=counts.ravel(),
                       minlength=like.n_models * rows)
    return flat.reshape(like.n_models, rows)


def posterior_mean(like: HMMDP, counts: np.ndarray, strength: float) -> np.ndarray:
    """``T_i(s, a, s')`` per entry, ``(M, nnz)``: the posterior mean of the pooled Dirichlet prior
    (module docstring); a row without data is the prior mean ``m``."""
    table = like.transitions
    row = _row_of_entry(table)
    successors = np.diff(table.indptr)[row]
    pooled = counts.sum(axis=0)
    prior_mean = (pooled + 1.0) / (np.bincount(row, weights=pooled, minlength=len(table.indptr) - 1)[row] + successors)
    total = row_counts(like, counts)[:, row] + strength
    seen = total > 0  # False only for alpha = 0 and no data
    return np.where(seen, (counts + strength * prior_mean) / np.where(seen, total, 1.0), prior_mean)


def fitted_priors(like: HMMDP, tracks: Tracks, weights: np.ndarray | None = None) -> np.ndarray:
    """``(tracks_i + 1) / (tracks + |M|)`` (``weights``: per track)."""
    per_class = np.bincount(tracks.track_label, weights=weights, minlength=like.n_models)
    return (per_class + 1.0) / (per_class.sum() + like.n_models)


def fit_model(like: HMMDP, tracks: Tracks, strength: float, fit_priors: bool = False,
              track_weights: np.ndarray | None = None) -> HMMDP:
    """``like`` with the transitions (and with ``fit_priors`` the priors) learnt from ``tracks``.

    ``track_weights`` (how often each track counts) is how :func:`bootstrap_values` resamples.
    """
    weights = None if track_weights is None else track_weights[tracks.track]
    prob = posterior_mean(like, transition_counts(like, tracks, weights), strength)
    table = like.transitions
    priors = fitted_priors(like, tracks, track_weights) if fit_priors else like.priors
    return dataclasses.replace(like, transitions=SuccessorTable(table.indptr, table.next_state, prob),
                               priors=priors, metadata={})


def count_table(like: HMMDP, counts: np.ndarray) -> dict:
    """``{class: {action: {state: {successor: n}}}}`` of the non-zero counts (for the file's metadata)."""
    table = like.transitions
    n = like.n_states
    row = _row_of_entry(table)
    out: dict = {}
    for i, name in enumerate(like.model_names):
        for e in np.flatnonzero(counts[i]):
            action, state = divmod(int(row[e]), n)
            (out.setdefault(name, {}).setdefault(like.actions[action], {})
             .setdefault(like.states[state], {}))[like.states[table.next_state[e]]] = int(round(counts[i, e]))
    return out


# ---------------------------------------------------------------------------- the report
@dataclass(frozen=True)
class HeldOut:
    """Log-likelihood of held-out transitions (nats), the fitted model against ``--like``."""

    folds: int
    transitions: int
    fitted: float
    like: float
    like_impossible: int  # held-out transitions to which --like gives probability 0

    def per_step(self) -> tuple[float, float]:
        return self.fitted / self.transitions, self.like / self.transitions


def held_out_log_likelihood(like: HMMDP, tracks: Tracks, strength: float, folds: int,
                            rng: np.random.Generator) -> HeldOut:
    """k-fold over tracks: each fold's transitions scored by the model fitted to the other folds
    (``log T_i(s, a, s')`` with ``i`` the label), and by ``like``."""
    if not 2 <= folds <= tracks.n_tracks:
        raise ValueError(f"{folds} folds need 2 to {tracks.n_tracks} (the number of tracks)")
    fold_of_track = rng.permutation(tracks.n_tracks) % folds
    fold = fold_of_track[tracks.track]
    total = transition_counts(like, tracks)
    fitted = 0.0
    for f in range(folds):
        held = fold == f
        train = total - transition_counts(like, tracks, held.astype(float))
        prob = posterior_mean(like, train, strength)
        with np.errstate(divide="ignore"):
            fitted += float(np.log(prob[tracks.label[held], tracks.entry[held]]).sum())
    like_prob = like.transitions.prob[tracks.label, tracks.entry]
    with np.errstate(divide="ignore"):
        like_ll = float(np.log(like_prob).sum())
    return HeldOut(folds, len(tracks), fitted, like_ll, int(np.count_nonzero(like_prob == 0)))


def bootstrap_values(like: HMMDP, task: Task, tracks: Tracks, strength: float, fit_priors: bool,
                     replicates: int, rng: np.random.Generator, progress: bool = False) -> np.ndarray:
    """Exact ``mu*`` of ``replicates`` models, each fitted to ``n_tracks`` tracks drawn with replacement."""
    from tqdm import tqdm

    values = np.empty(replicates)
    for b in tqdm(range(replicates), desc="bootstrap", unit="fit", leave=False, file=sys.stderr,
                  disable=not progress):
        weights = np.bincount(rng.integers(tracks.n_tracks, size=tracks.n_tracks), minlength=tracks.n_tracks)
        model = fit_model(like, tracks, strength, fit_priors, weights.astype(float))
        values[b] = solve_exact(ExplicitProblem(model, task)).value
    return values


#: The bootstrap interval is this central fraction of the replicates' ``mu*``.
BOOTSTRAP_CONFIDENCE = 0.9


def fit_report(like: HMMDP, task: Task, tracks: Tracks, strength: float, fit_priors: bool, *, folds: int,
               replicates: int, min_count: int, seed: int, progress: bool = False) -> tuple[HMMDP, dict]:
    """The fitted model (named ``<like>-fitted``; its metadata holds the counts) and the report,
    a JSON-ready mapping.

    Rows are counted only where ``like`` allows more than one successor (the others are fixed);
    a row is *thin* with fewer than ``min_count`` transitions.  There are at most as many folds as
    tracks (none for one track).  The folds and the bootstrap draw
    from ``seed``: the same seed gives the same report.
    """
    fold_rng, bootstrap_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    model = fit_model(like, tracks, strength, fit_priors)
    counts = transition_counts(like, tracks)
    per_row = row_counts(like, counts)
    free = np.diff(like.transitions.indptr) > 1
    classes, thin = {}, []
    for i, name in enumerate(like.model_names):
        n = per_row[i, free]
        classes[name] = {"tracks": int(np.count_nonzero(tracks.track_label == i)),
                         "transitions": int(np.count_nonzero(tracks.label == i)), "rows": int(free.sum()),
                         "rows_seen": int(np.count_nonzero(n > 0)), "rows_unseen": int(np.count_nonzero(n == 0)),
                         "rows_thin": int(np.count_nonzero((n > 0) & (n < min_count)))}
        for r in np.flatnonzero(free & (per_row[i] > 0) & (per_row[i] < min_count)):
            action, state = divmod(int(r), like.n_states)
            thin.append({"class": name, "action": like.actions[action], "state": like.states[state],
                         "transitions": int(per_row[i, r])})
    thin.sort(key=lambda row: row["transitions"])
    held = (held_out_log_likelihood(like, tracks, strength, min(folds, tracks.n_tracks), fold_rng)
            if tracks.n_tracks >= 2 else None)
    values = bootstrap_values(like, task, tracks, strength, fit_priors, replicates, bootstrap_rng, progress)
    tail = (1.0 - BOOTSTRAP_CONFIDENCE) / 2 * 100
    report = {
        "model": like.name, "tracks": tracks.n_tracks, "transitions": len(tracks), "prior_strength": strength,
        "fit_priors": fit_priors, "priors": dict(zip(like.model_names, map(float, model.priors))),
        "classes": classes, "min_count": min_count, "thin_rows": thin,
        "held_out": None if held is None else {
            "folds": held.folds, "transitions": held.transitions, "fitted_per_step": held.per_step()[0],
            "like_per_step": held.per_step()[1], "like_impossible": held.like_impossible},
        "mu": {"fitted": solve_exact(ExplicitProblem(model, task)).value,
               "like": solve_exact(ExplicitProblem(like, task)).value,
               "horizon": task.horizon, "cost_bound": task.cost_bound,
               "bootstrap": {"replicates": replicates, "confidence": BOOTSTRAP_CONFIDENCE,
                             "lower": float(np.percentile(values, tail)) if replicates else None,
                             "upper": float(np.percentile(values, 100 - tail)) if replicates else None}},
        "seed": seed,
    }
    metadata = {"fit": {"prior_strength": strength, "fit_priors": fit_priors, "tracks": tracks.n_tracks,
                        "transitions_per_class": {c: v["transitions"] for c, v in classes.items()},
                        "counts": count_table(like, counts)}}
    return dataclasses.replace(model, name=f"{like.name}-fitted", metadata=metadata), report
