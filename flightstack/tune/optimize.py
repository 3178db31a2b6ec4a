"""The search: scipy.optimize Nelder-Mead over ``space.SPACE`` (log coordinates), bounded.

Why Nelder-Mead: the cost is measured by flying (noisy in the last digits, no gradient, a
failed flight is a cliff), the space has nine dimensions and the budget is tens of candidates;
a derivative-free simplex started from a designed point spends that budget near it, where an
evolutionary or Bayesian search (Optuna) would spend most of it exploring a space we already
know the reasonable region of. Every candidate flies the same flights with the same seed, so two
candidates differ only by their parameters.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from flightstack.tune import flights, space


def evaluate(values: dict[str, Any], seed: int, position_law: str = "ude") -> dict[str, Any]:
    """Fly every cost flight for one candidate; its cost, terms and flights."""
    results = [flights.fly(f, seed) for f in flights.cost_flights(values, position_law)]
    out = flights.combine(results)
    out["flights"] = results
    return out


def tune(
    *,
    budget: int,
    seed: int,
    progress: Callable[[str], None] | None = None,
    evaluate_fn: Callable[[dict[str, Any], int], dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Search for ``budget`` candidate evaluations; returns the best candidate and the history.

    ``evaluate_fn(values, seed)`` defaults to ``evaluate`` (flying); tests pass a model."""
    from scipy.optimize import minimize

    ev = evaluate_fn or evaluate
    history: list[dict[str, Any]] = []
    best: dict[str, Any] = {"cost": math.inf}
    t0 = time.perf_counter()

    def f(u: Any) -> float:
        nonlocal best
        if len(history) >= budget:
            return best["cost"] + 1.0  # out of budget: the simplex stops improving
        vals = space.values_of(list(u))
        r = ev(vals, seed)
        rec = {"n": len(history) + 1, "values": vals, "cost": r["cost"], "terms": r["terms"]}
        history.append(rec)
        if r["cost"] < best["cost"]:
            best = rec
        if progress is not None:
            terms = ", ".join(f"{k} {v:.3g}" for k, v in r["terms"].items())
            progress(f"[{rec['n']}/{budget}] cost {r['cost']:.3f} ({terms}); best {best['cost']:.3f}")
        return float(r["cost"])

    x0 = space.start_vector()
    # initial simplex: +-30 % around the design on each axis
    simplex = [x0] + [[v + (0.3 if i == j else 0.0) for j, v in enumerate(x0)] for i in range(len(x0))]
    minimize(
        f,
        x0,
        method="Nelder-Mead",
        options={"maxfev": budget, "initial_simplex": simplex, "xatol": 0.02, "fatol": 0.01},
    )
    return {
        "best": best,
        "history": history,
        "wall_s": time.perf_counter() - t0,
        "budget": budget,
        "seed": seed,
    }
