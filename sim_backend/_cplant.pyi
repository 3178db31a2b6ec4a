"""Type stub of the C extension built from _cplant.c (see sim_backend/native.py)."""

from typing import Any

SOURCE_SHA256: str
SCALAR_CONSTANTS: dict[str, float]

def run_steps(
    n_steps: int, S: Any, I: Any, P: Any, FP: Any, FS: Any, D: Any, NRM: Any, OUT: Any, /
) -> int: ...
def layout() -> dict[str, int]: ...
