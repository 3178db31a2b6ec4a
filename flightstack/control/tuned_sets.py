"""Parameter sets chosen by ``flightstack tune`` (generated: edit by re-tuning, not by hand).

Each entry: ``values`` (the overrides over the ``paper`` set that make it; each axis's PID is the
tracking PID of its UDE channel, see ``flightstack.control.params.params_from_values``) and
``provenance`` (the command, seed, budget, the cost and its terms, the code version).
"""

from typing import Any

TUNED_SETS: dict[str, dict[str, Any]] = {
    "tuned_hummingbird": {
        "provenance": {
            "budget": 24,
            "command": "flightstack tune --name tuned_hummingbird --budget 24 --seed 1",
            "commit": "281fc73",
            "cost": 2.8722,
            "evaluations": 24,
            "fixed_added_after": "ground_hold_depth_m 0.02 (space.py FIXED, not searched)",
            "optimizer": "scipy.optimize.minimize Nelder-Mead (flightstack/tune/optimize.py)",
            "seed": 1,
            "start_cost": 3.0039,
            "terms": {
                "drop_peak_m": 0.07366,
                "eight_rmse_m": 0.03356,
                "failed_flights": 0,
                "noise": 4.44707,
                "saturated_frac": 0.0,
                "spread_rmse_m": 0.03758,
            },
            "wall_s": 912.3,
        },
        "values": {
            "feedforward": "full",
            "ground_hold_depth_m": 0.02,
            "pitch.T_s": 0.027618,
            "pitch.b": 0.007,
            "pitch.k_per_s": 13.826247,
            "pitch.lambda_per_s": 2.0,
            "roll.T_s": 0.027618,
            "roll.b": 0.007,
            "roll.k_per_s": 13.826247,
            "roll.lambda_per_s": 2.0,
            "x.T_s": 0.331415,
            "x.b": 0.10197162129779283,
            "x.k_per_s": 1.914033,
            "x.lambda_per_s": 1.428901,
            "y.T_s": 0.331415,
            "y.b": 0.10197162129779283,
            "y.k_per_s": 1.914033,
            "y.lambda_per_s": 1.428901,
            "z.T_s": 0.165707,
            "z.b": 0.552358,
            "z.k_per_s": 3.314149,
            "z.lambda_per_s": 3.314149,
        },
    },
}
