"""Shared fixture: the ``Flight`` objects a test's flights create (to reach them from hooks)."""

from __future__ import annotations

from typing import Any

import pytest

import flightstack.runtime.app as app


@pytest.fixture
def flights(monkeypatch: pytest.MonkeyPatch) -> list[app.Flight]:
    """Every ``Flight`` built while the test runs, in order."""
    made: list[app.Flight] = []
    orig = app.Flight.__init__

    def init(self: app.Flight, *a: Any, **k: Any) -> None:
        orig(self, *a, **k)
        made.append(self)

    monkeypatch.setattr(app.Flight, "__init__", init)
    return made
