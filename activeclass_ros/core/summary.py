"""The one summary of many target episodes: every command's text and JSON use these fields.

Fields (rates are over ``episodes``; documented in ``docs/semantics.md``):

* ``episodes`` -- target episodes counted;
* ``classified`` / ``classified_rate`` / ``classified_ci90`` -- the belief reached the goal
  ``G`` (the paper's success: with the true model drawn from the prior it estimates ``P_max``);
* ``correct`` / ``correct_rate`` / ``correct_ci90`` -- classified, with the true value;
* ``wrong`` / ``wrong_rate`` -- classified, with a value the true model does not have;
* ``outcomes`` -- episodes per :class:`~activeclass_ros.core.outcome.Outcome` name (every
  terminal outcome listed, zeros included): ``CLASSIFIED``, the failure causes ``UNSAFE``,
  ``HORIZON_REACHED``, ``COST_EXHAUSTED``, and online ``TIMEOUT`` / ``ABORTED`` / ``MODEL_MISMATCH``;
* ``mean_cost`` / ``mean_steps`` -- over the decided episodes (``None`` if there is none);
* ``decisions`` -- planner calls; ``mean_simulations`` -- simulations per decision;
* ``latency_p50`` / ``latency_p95`` / ``latency_max`` -- seconds per decision (planner time
  offline; observation stamp -> action stamp online), ``planning_time_p50`` / ``_p95`` --
  the planner's own seconds;
* ``per_model`` -- per true model: ``episodes``, ``classified_rate``, ``correct_rate``;
* ``seconds`` -- wall time of the run.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Iterable

import numpy as np

from .episode import EpisodeResult
from .outcome import Outcome

#: Two-sided normal quantile of the reported 90% interval.
Z90 = 1.6448536269514722

#: The outcomes a summary counts, in this order.
COUNTED = tuple(o for o in Outcome if o != Outcome.OPEN)


def wilson_interval(successes: int, trials: int, z: float = Z90) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (two-sided, normal quantile ``z``)."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denominator = 1.0 + z * z / trials
    center = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return (max(0.0, center - half), min(1.0, center + half))


def summarise(results: Iterable[EpisodeResult], seconds: float = 0.0) -> dict:
    """The summary of ``results`` (see the module docstring for the fields)."""
    results = list(results)
    n = len(results)
    decided = [r for r in results if r.decided]
    latencies = [t for r in results for t in r.latencies]
    planning = [t for r in results for t in r.planning_times]
    counts = Counter(r.outcome for r in results)
    classified = sum(r.classified for r in results)
    correct = sum(r.correct for r in results)
    wrong = sum(r.wrong for r in results)

    def rate(k: int, of: int = n) -> float:
        return k / of if of else 0.0

    def pct(values: list[float], q: float) -> float | None:
        return float(np.percentile(values, q)) if values else None

    per_model = {}
    for name in sorted({r.true_model for r in results if r.true_model}):
        runs = [r for r in results if r.true_model == name]
        per_model[name] = {"episodes": len(runs), "classified_rate": rate(sum(r.classified for r in runs), len(runs)),
                           "correct_rate": rate(sum(r.correct for r in runs), len(runs))}
    return {
        "episodes": n,
        "classified": classified, "classified_rate": rate(classified),
        "classified_ci90": list(wilson_interval(classified, n)),
        "correct": correct, "correct_rate": rate(correct), "correct_ci90": list(wilson_interval(correct, n)),
        "wrong": wrong, "wrong_rate": rate(wrong),
        "outcomes": {o.name: counts.get(o, 0) for o in COUNTED},
        "mean_cost": float(np.mean([r.cost for r in decided])) if decided else None,
        "mean_steps": float(np.mean([r.steps for r in decided])) if decided else None,
        "decisions": len(planning),
        "mean_simulations": rate(sum(r.simulations for r in results), len(planning)),
        "latency_p50": pct(latencies, 50), "latency_p95": pct(latencies, 95),
        "latency_max": max(latencies) if latencies else None,
        "planning_time_p50": pct(planning, 50), "planning_time_p95": pct(planning, 95),
        "per_model": per_model,
        "seconds": seconds,
    }


def summary_text(s: dict, latency: str = "planner time per decision") -> list[str]:
    """The summary as the lines every command prints; ``latency`` says what the latency measures."""
    def ms(x: float | None) -> str:
        return "n/a" if x is None else f"{x * 1000:.1f} ms"

    n = s["episodes"]
    lines = [
        f"  classified      {s['classified_rate']:.3f}  ({s['classified']}/{n} reached the goal, "
        f"90% CI {s['classified_ci90'][0]:.3f}-{s['classified_ci90'][1]:.3f})",
        f"  correct         {s['correct_rate']:.3f}  ({s['correct']}/{n}, 90% CI {s['correct_ci90'][0]:.3f}-"
        f"{s['correct_ci90'][1]:.3f}); wrong {s['wrong_rate']:.3f} ({s['wrong']}/{n})",
        "  outcomes        " + ", ".join(f"{k} {v}" for k, v in s["outcomes"].items() if v),
    ]
    if s["mean_cost"] is not None:
        lines.append(f"  mean cost       {s['mean_cost']:.3f}   mean steps {s['mean_steps']:.3f}")
    lines.append(f"  latency         p50 {ms(s['latency_p50'])}, p95 {ms(s['latency_p95'])}, "
                 f"max {ms(s['latency_max'])} ({latency})")
    lines.append(f"  decisions       {s['decisions']}, {s['mean_simulations']:.0f} simulations each")
    return lines
