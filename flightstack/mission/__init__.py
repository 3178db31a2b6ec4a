"""Missions: YAML schema and validation, reference trajectories, the pure mission runner and
the ``expect:`` judge. Reference: docs/missions.md."""
