"""``flightstack tune``: choose UDE parameters by flying (issue 18 item 3).

- ``space``: the tuned parameters (per loop: lambda, k, the filter's T, the z input gain), their
  bounds and the starting design, searched in log space.
- ``flights``: the cost flights (missions flown by the campaign engine's flight function, the
  real runtime in lockstep with the in-process simulator and its default sensors) and the cost
  terms measured from their logs.
- ``optimize``: the search (scipy.optimize Nelder-Mead, bounded budget, seeded) and its record.
- ``freq``: the eq 42 frequency responses (disturbance to error, measurement noise to command)
  and their plot beside the paper's set.
- ``writer``: writes the chosen set with its provenance into
  ``flightstack/control/tuned_sets.py`` (read by ``flightstack.control.params``).
"""
