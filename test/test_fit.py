"""`activeclass fit`: class models learnt from labelled tracks (CSV files and recorded bags).

Tracks are sampled from known models (uniformly random actions) and the fitted transitions and
mu* compared with the true ones; small hand-made tracks check the estimator against values
worked out by hand; the bag test counts the recorded transitions independently.
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from activeclass_ros.bag.reader import read_bag
from activeclass_ros.cli import main
from activeclass_ros.core.exact import solve_exact
from activeclass_ros.core.explicit_problem import ExplicitProblem
from activeclass_ros.core.model_file import load_model_file, write_model_file
from activeclass_ros.domains.scenarios import load_problem
from activeclass_ros.online.interface import GROUND_TRUTH_TYPE, OBSERVATION_TYPE

BAGS = Path(__file__).resolve().parents[1] / "bags"

#: The two-coin model of docs/model_format.md: flip moves between heads and tails, wait stays.
TWO_COINS = """\
name: two-coins
states: [heads, tails]
actions: [flip, wait]
initial_state: heads
costs: [[1, 0], [1, 0]]
attributes: [coin]
models:
  - name: fair
    prior: 0.5
    attributes: {coin: fair}
    transitions:
      flip: [[0.5, 0.5], [0.5, 0.5]]
      wait: [[1, 0], [0, 1]]
  - name: biased
    prior: 0.5
    attributes: {coin: biased}
    transitions:
      flip: [[0.9, 0.1], [0.9, 0.1]]
      wait: [[1, 0], [0, 1]]
task:
  attribute: coin
  thresholds: {fair: 0.8, biased: 0.8}
  horizon: 6
  cost_bound: 4
"""
HEADER = "track_id,label,step,state,action\n"


def sample_tracks(model, n_tracks: int, n_steps: int, seed: int, random_start: bool = False) -> list[list]:
    """CSV rows of ``n_tracks`` tracks of ``n_steps`` transitions each: classes drawn from the prior,
    actions uniformly at random, the start the initial state (or uniform with ``random_start``)."""
    rng = np.random.default_rng(seed)
    labels = rng.choice(model.n_models, size=n_tracks, p=model.priors)
    state = (rng.integers(model.n_states, size=n_tracks) if random_start
             else np.full(n_tracks, model.initial_state))
    successor, prob = model.transitions.padded
    lengths = np.diff(model.transitions.indptr)
    steps = []
    for _ in range(n_steps):
        action = rng.integers(model.n_actions, size=n_tracks)
        steps.append((state, action))
        row = action * model.n_states + state
        drawn = (prob[row, labels].cumsum(axis=1) < rng.random(n_tracks)[:, None]).sum(axis=1)
        state = successor[row, np.minimum(drawn, lengths[row] - 1)]
    steps.append((state, None))
    return [[f"t{t}", model.model_names[labels[t]], k, model.states[s[t]], "" if a is None else model.actions[a[t]]]
            for t in range(n_tracks) for k, (s, a) in enumerate(steps)]


def write_csv(path: Path, rows: list[list]) -> Path:
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["track_id", "label", "step", "state", "action"])
        writer.writerows(rows)
    return path


def fit_json(capsys, *args) -> dict:
    assert main(["fit", *map(str, args), "--json"]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def row_errors(true_model, fitted_model, counts: dict, at_least: int) -> list[float]:
    """Largest |T_fit - T_true| of every row (class, action, state) with ``at_least`` transitions."""
    errors = []
    for i, name in enumerate(true_model.model_names):
        for k, action in enumerate(true_model.actions):
            for state, successors in counts.get(name, {}).get(action, {}).items():
                if sum(successors.values()) >= at_least:
                    s = true_model.state_index[state]
                    errors.append(float(np.abs(fitted_model.transition_matrix(i, k)[s]
                                               - true_model.transition_matrix(i, k)[s]).max()))
    return errors


def test_fit_recovers_the_intruder_from_2000_tracks(tmp_path, capsys):
    """The issue's criterion: rows seen 200+ times within 0.10, mu* within 0.02 of the true 0.8094.

    mu* is a discontinuous function of T (a belief path crosses a threshold or not), so at 2000
    tracks of 30 steps the fitted mu* spreads with the sample: sampling seeds 1-29 gave errors
    within 0.02 for 23 of them (largest 0.043) and transition errors of at most 0.097.  Seed 1
    was the first tried; the bootstrap interval is what tells a user this spread.
    """
    truth = load_problem("intruder")
    tracks = write_csv(tmp_path / "tracks.csv", sample_tracks(truth.model, 2000, 30, seed=1))
    out = tmp_path / "fitted.yaml"
    report = fit_json(capsys, tracks, "--like", "intruder", "--out", out)
    fitted, task = load_model_file(out)
    errors = row_errors(truth.model, fitted, fitted.metadata["fit"]["counts"], 200)
    assert len(errors) > 100 and max(errors) <= 0.10
    true_value = solve_exact(truth).value
    assert report["mu"]["like"] == pytest.approx(true_value, abs=1e-12)
    assert report["mu"]["fitted"] == pytest.approx(true_value, abs=0.02)
    assert solve_exact(ExplicitProblem(fitted, task)).value == pytest.approx(report["mu"]["fitted"], abs=1e-12)
    boot = report["mu"]["bootstrap"]
    assert boot["replicates"] == 200 and boot["lower"] < true_value < boot["upper"]
    assert boot["upper"] - boot["lower"] < 0.1
    assert report["transitions"] == 60000 and sum(c["tracks"] for c in report["classes"].values()) == 2000
    # the same data, read as text: the interval is in the report
    assert main(["fit", str(tracks), "--like", "intruder", "--out", str(out), "--force"]) == 0
    text = capsys.readouterr().out
    assert f"90% bootstrap interval {boot['lower']:.4f}-{boot['upper']:.4f} (200 resamples" in text


@pytest.mark.parametrize("seed", [3, 8])
def test_fit_recovers_random_models(tmp_path, capsys, seed):
    from random_models import random_model_data
    from activeclass_ros.core.model_file import model_from_dict

    truth, task = model_from_dict(random_model_data(seed))
    like = tmp_path / "like.yaml"
    write_model_file(like, truth, task)
    tracks = write_csv(tmp_path / "tracks.csv", sample_tracks(truth, 600, 20, seed=seed, random_start=True))
    out = tmp_path / "fitted.yaml"
    fit_json(capsys, tracks, "--like", like, "--out", out, "--bootstrap", "0")
    fitted, _ = load_model_file(out)
    errors = row_errors(truth, fitted, fitted.metadata["fit"]["counts"], 200)
    assert len(errors) >= truth.n_models * truth.n_actions and max(errors) <= 0.10


def test_counts_and_rows_match_an_independent_estimate(tmp_path, capsys):
    """Every count in the file's metadata is the CSV's, and every row is the documented formula."""
    truth = load_problem("medical").model
    rows = sample_tracks(truth, 60, 8, seed=4)
    tracks = write_csv(tmp_path / "tracks.csv", rows)
    out = tmp_path / "fitted.yaml"
    alpha = 2.5
    fit_json(capsys, tracks, "--like", "medical", "--out", out, "--prior", alpha, "--bootstrap", "0")
    fitted, _ = load_model_file(out)
    counted = Counter((a[1], a[4], a[3], b[3]) for a, b in zip(rows, rows[1:]) if a[0] == b[0])
    assert stored_counts(fitted) == dict(counted)
    for k, action in enumerate(truth.actions):
        for s, state in enumerate(truth.states):
            allowed = [t for t in truth.states if any(truth.transition_matrix(i, k)[s, truth.state_index[t]] > 0
                                                      for i in range(truth.n_models))]
            pooled = {t: sum(counted[(c, action, state, t)] for c in truth.model_names) for t in allowed}
            prior_mean = {t: (pooled[t] + 1) / (sum(pooled.values()) + len(allowed)) for t in allowed}
            for i, name in enumerate(truth.model_names):
                n = {t: counted[(name, action, state, t)] for t in allowed}
                row = fitted.transition_matrix(i, k)[s]
                for t in truth.states:
                    expected = (n[t] + alpha * prior_mean[t]) / (sum(n.values()) + alpha) if t in allowed else 0.0
                    assert row[truth.state_index[t]] == pytest.approx(expected, abs=1e-12), (name, action, state, t)


def coin_tracks(tmp_path) -> Path:
    return write_file(tmp_path / "coins.csv", HEADER + "\n".join([
        "a,fair,0,heads,flip", "a,fair,1,tails,flip", "a,fair,2,heads,wait", "a,fair,3,heads,",
        "b,biased,0,heads,flip", "b,biased,1,heads,flip", "b,biased,2,heads,",
        "c,fair,5,tails,wait", "c,fair,6,tails,"]) + "\n")


def write_file(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_hand_worked_rows_unseen_rows_and_priors(tmp_path, capsys):
    """alpha = 1: flip from heads has pooled counts heads 2, tails 1, so m = (3/5, 2/5); fair saw tails
    once: (0 + 3/5, 1 + 2/5) / 2; biased saw heads twice: (2 + 3/5, 2/5) / 3.  Biased never flipped
    from tails: its row is the pooled m = (2/3, 1/3) (fair's one heads).  Priors (2+1)/5, (1+1)/5."""
    like = write_file(tmp_path / "coins.yaml", TWO_COINS)
    out = tmp_path / "fitted.yaml"
    report = fit_json(capsys, coin_tracks(tmp_path), "--like", like, "--out", out, "--fit-priors", "--bootstrap", "0")
    fitted, _ = load_model_file(out)
    flip = 0
    np.testing.assert_allclose(fitted.transition_matrix(0, flip), [[0.3, 0.7], [5 / 6, 1 / 6]], atol=1e-12)
    np.testing.assert_allclose(fitted.transition_matrix(1, flip), [[2.6 / 3, 0.4 / 3], [2 / 3, 1 / 3]], atol=1e-12)
    np.testing.assert_allclose(fitted.transition_matrix(1, 1), np.eye(2))  # wait: one successor allowed
    np.testing.assert_allclose(fitted.priors, [0.6, 0.4], atol=1e-12)
    assert report["priors"] == pytest.approx({"fair": 0.6, "biased": 0.4})
    assert report["classes"]["biased"] == {"tracks": 1, "transitions": 2, "rows": 2, "rows_seen": 1,
                                           "rows_unseen": 1, "rows_thin": 1}
    assert report["thin_rows"][0] == {"class": "fair", "action": "flip", "state": "heads", "transitions": 1}
    assert fitted.name == "two-coins-fitted" and fitted.metadata["fit"]["sources"] == [str(tmp_path / "coins.csv")]


def test_held_out_likelihood_prefers_the_fitted_model_over_a_wrong_like(tmp_path, capsys):
    """Tracks from gamma = 0.1, --like at gamma = 0.5: the fitted model predicts held-out steps
    better than --like; the true model as --like predicts them better, but by less than 0.05 nats."""
    truth = load_problem("intruder")
    tracks = write_csv(tmp_path / "tracks.csv", sample_tracks(truth.model, 400, 30, seed=2))
    wrong = tmp_path / "wrong.yaml"
    assert main(["export", "intruder", "--set", "gamma=0.5", "--out", str(wrong)]) == 0
    capsys.readouterr()
    out = tmp_path / "fitted.yaml"
    held = fit_json(capsys, tracks, "--like", wrong, "--out", out, "--bootstrap", "0")["held_out"]
    assert held["folds"] == 5 and held["transitions"] == 12000 and held["like_impossible"] == 0
    assert held["fitted_per_step"] > held["like_per_step"] + 0.05
    held = fit_json(capsys, tracks, "--like", "intruder", "--out", out, "--force", "--bootstrap", "0")["held_out"]
    assert held["like_per_step"] - 0.05 < held["fitted_per_step"] < held["like_per_step"]


def recorded_counts(bag_path: Path, leave_out: tuple[int, ...] = ()) -> tuple[dict, Counter]:
    """The ground truth per (target, episode) and the bag's transitions (class, applied action,
    state, next state) counted from consecutive observations, without the episodes ``leave_out``."""
    bag = read_bag(bag_path)
    truth = {(m.target_id, m.episode): m.model_name for m in map(bag.decode, bag.of_type(GROUND_TRUTH_TYPE))}
    observations = [bag.decode(m) for m in bag.of_type(OBSERVATION_TYPE)]
    return truth, Counter((truth[(a.target_id, a.episode)], b.last_action, a.state, b.state)
                          for a, b in zip(observations, observations[1:])
                          if (a.target_id, a.episode) == (b.target_id, b.episode) and b.step == a.step + 1
                          and a.episode not in leave_out)


def stored_counts(model) -> dict:
    return {(c, a, s, t): n for c, by_a in model.metadata["fit"]["counts"].items() for a, by_s in by_a.items()
            for s, by_t in by_s.items() for t, n in by_t.items()}


def test_fit_from_a_recorded_bag(tmp_path, capsys):
    """bags/intruder.mcap: each episode a track labelled by its ground truth; the counts are those
    of the observations' consecutive states and applied (next step's last) actions."""
    bag_path = BAGS / "intruder.mcap"
    truth, expected = recorded_counts(bag_path)
    out = tmp_path / "fitted.yaml"
    report = fit_json(capsys, bag_path, "--like", "intruder", "--out", out)
    assert report["sources"] == [{"path": str(bag_path), "kind": "bag", "tracks": len(truth),
                                  "transitions": sum(expected.values()), "without_ground_truth": 0,
                                  "single_observation": 0, "repeated": 0, "damage": ""}]
    assert stored_counts(load_model_file(out)[0]) == dict(expected)
    assert report["tracks"] == 6 and report["transitions"] == 30
    boot = report["mu"]["bootstrap"]
    assert boot["lower"] <= report["mu"]["fitted"] <= boot["upper"]


@pytest.mark.parametrize("text, line, message", [
    ("a,fair,0,edge,flip\na,fair,1,heads,\n", 2, "unknown state 'edge'"),
    ("a,fair,0,heads,jump\na,fair,1,heads,\n", 2, "unknown action 'jump'"),
    ("a,cat,0,heads,flip\na,cat,1,heads,\n", 2, "unknown label 'cat'"),
    ("a,fair,0,heads,flip\na,fair,2,tails,\n", 3, "has step 2 after step 0"),
    ("a,fair,0,heads,flip\na,fair,1,tails,flip\na,fair,1,tails,\n", 4, "has step 1 after step 1"),
    ("a,fair,0,heads,\n", 2, "has one row"),
    ("a,fair,nan,heads,flip\na,fair,1,heads,\n", 2, "step 'nan' is not an integer"),
    ("a,fair,0,nan,flip\na,fair,1,heads,\n", 2, "unknown state 'nan'"),
    ("a,fair,0,heads,wait\na,fair,1,tails,\n", 3, "moves heads -> tails under 'wait'"),
    ("a,fair,0,heads,flip\na,fair,1,tails,flip\n", 3, "ends at step 1 with action 'flip'"),
    ("a,fair,0,heads,\na,fair,1,tails,\n", 2, "has no action at step 0"),
    ("a,fair,0,heads,flip\na,biased,1,tails,\n", 3, "is labelled 'biased' here but 'fair'"),
    ("a,fair,0,heads\n", 2, "4 fields, the header has 5"),
])
def test_bad_tracks_are_one_line_naming_file_and_line(tmp_path, capsys, text, line, message):
    like = write_file(tmp_path / "coins.yaml", TWO_COINS)
    tracks = write_file(tmp_path / "bad.csv", HEADER + text)
    out = tmp_path / "fitted.yaml"
    assert main(["fit", str(tracks), "--like", str(like), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{tracks}:{line}: " in err and message in err, err
    assert sorted(tmp_path.iterdir()) == sorted([like, tracks])  # nothing written, no temporary left


@pytest.mark.parametrize("header, message", [
    ("track_id,label,step,state\n", ":1: missing column 'action'"),
    ("", ": empty file"),
    (HEADER, ": no rows after the header"),
])
def test_bad_header(tmp_path, capsys, header, message):
    like = write_file(tmp_path / "coins.yaml", TWO_COINS)
    tracks = write_file(tmp_path / "bad.csv", header)
    assert main(["fit", str(tracks), "--like", str(like), "--out", str(tmp_path / "f.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{tracks}{message}" in err, err
    assert not (tmp_path / "f.yaml").exists()


def test_existing_output_needs_force_and_runs_are_seeded(tmp_path, capsys):
    like = "medical"
    tracks = write_csv(tmp_path / "tracks.csv", sample_tracks(load_problem("medical").model, 60, 8, seed=5))
    out = write_file(tmp_path / "fitted.yaml", "precious\n")
    assert main(["fit", str(tracks), "--like", like, "--out", str(out)]) == 2
    assert "exists; give --force" in capsys.readouterr().err and out.read_text() == "precious\n"
    first = fit_json(capsys, tracks, "--like", like, "--out", out, "--force", "--seed", 7, "--bootstrap", 50)
    written = out.read_bytes()
    again = fit_json(capsys, tracks, "--like", like, "--out", out, "--force", "--seed", 7, "--bootstrap", 50)
    assert again == first and out.read_bytes() == written
    other = fit_json(capsys, tracks, "--like", like, "--out", out, "--force", "--seed", 8, "--bootstrap", 50)
    assert other["mu"]["fitted"] == first["mu"]["fitted"] and other["held_out"] != first["held_out"]
    assert other["mu"]["bootstrap"] != first["mu"]["bootstrap"]


@pytest.mark.parametrize("args, message", [
    (["--like", "wildlife"], "has no explicit model to fit"),
    (["--like", "intruder"], "unknown state 'heads'"),
    (["--like", "intruder", "--prior", "-1"], "need --prior >= 0"),
])
def test_unusable_like_or_options(tmp_path, capsys, args, message):
    out = tmp_path / "f.yaml"
    assert main(["fit", str(coin_tracks(tmp_path)), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_bag_episodes_without_a_transition_or_ground_truth_are_counted(tmp_path, capsys):
    """bags/intruder.mcap copied with episode 1's ground truth dropped, episode 2 cut to its step 0
    and one observation sent twice: those are counted, and the rest gives the same counts."""
    from activeclass_ros.bag.metadata import RUN_RECORD
    from activeclass_ros.bag.writer import BagWriter

    source = read_bag(BAGS / "intruder.mcap")
    edited = tmp_path / "edited.mcap"
    with BagWriter(edited, metadata={RUN_RECORD: source.metadata[RUN_RECORD]}) as writer:
        channels = {}
        repeated = False
        for message in source.messages(OBSERVATION_TYPE, GROUND_TRUTH_TYPE):
            m = source.decode(message)
            if (message.channel.type_name == GROUND_TRUTH_TYPE and m.episode == 1) or \
                    (message.channel.type_name == OBSERVATION_TYPE and m.episode == 2 and m.step > 0):
                continue
            c = message.channel
            if c.id not in channels:
                channels[c.id] = writer.add_topic(c.topic, c.type_name, definition=c.definition)
            copies = 2 if c.type_name == OBSERVATION_TYPE and m.step == 1 and not repeated else 1
            repeated = repeated or copies == 2
            for _ in range(copies):
                writer.write(channels[c.id], message.data, message.log_time)
    out = tmp_path / "fitted.yaml"
    report = fit_json(capsys, edited, "--like", "intruder", "--out", out, "--bootstrap", 0)
    source_report = report["sources"][0]
    assert (source_report["without_ground_truth"], source_report["single_observation"],
            source_report["repeated"], source_report["tracks"]) == (1, 1, 1, 4)
    expected = recorded_counts(BAGS / "intruder.mcap", leave_out=(1, 2))[1]
    assert report["tracks"] == 4 and report["transitions"] == sum(expected.values())
    assert stored_counts(load_model_file(out)[0]) == dict(expected)
    assert main(["fit", str(edited), "--like", "intruder", "--out", str(out), "--force", "--bootstrap", "0"]) == 0
    assert "skipped 1 episodes without ground truth and 1 with one observation; 1 repeated" in capsys.readouterr().out
