"""Which implementation of the simulator's inner loop a :class:`~sim_backend.sim.Simulation` runs.

Two implementations of ``run_steps`` exist, with the same semantics:

- ``c``: :mod:`sim_backend._cplant`, a C extension built at install (``pip install -e .``,
  ``make``): what flights use. No JIT, no LLVM in the process (that is what keeps a flight under
  the 150 MB memory target), no warm-up.
- ``python``: :func:`sim_backend.kernel.run_steps`, the readable reference (about 100x slower).
  The C file is a line-by-line port of it, and ``tests/unit/sim/test_sim_native.py`` holds the
  two together on every code path.

Choice: the ``kernel`` argument of :class:`Simulation`, else ``FLIGHTSTACK_SIM_KERNEL``
(``auto`` | ``c`` | ``python``), else ``auto``: C when it is built, the reference with a one-line
warning when it is not (no C compiler at install). A C build that does not match this checkout
(the C source changed since it was compiled, or its index constants differ from
:mod:`sim_backend.layout`) is never used: it would fly different physics from the source in
front of you. ``auto`` and ``c`` then raise :class:`SimKernelError` saying how to rebuild.
"""

from __future__ import annotations

import hashlib
import os
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

from flightstack.core.errors import ConfigError

KERNEL_ENV = "FLIGHTSTACK_SIM_KERNEL"
KERNELS = ("auto", "c", "python")
REBUILD_HINT = "rebuild it with `make build` (or `pip install -e .`)"
C_SOURCE = Path(__file__).resolve().parent / "_cplant.c"

RunSteps = Callable[..., int]


class SimKernelError(ConfigError):
    """The requested simulator kernel cannot be used (exit code 2 from the CLI)."""


_warned_fallback = False


def source_sha256(path: Path = C_SOURCE) -> str | None:
    """SHA-256 of the C source beside the package, ``None`` when it is not shipped (wheel)."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def expected_layout() -> dict[str, int | float]:
    """The constants the C build must have been compiled with, from the Python modules."""
    from sim_backend import kernel, layout, sensors, vehicle_fc

    out: dict[str, int | float] = {}
    for mod, prefixes in (
        (layout, ("X_", "S_", "I_", "P_", "MODE_", "KIND_", "OUT_", "N")),
        (vehicle_fc, ("FP_", "FS_", "NF")),
    ):
        for name, value in vars(mod).items():
            if name.isupper() and name.startswith(prefixes) and isinstance(value, int):
                out[name] = value
    out.pop("NRM_PER_STEP", None)  # the caller's refill rule, not compiled in
    out["FLOW_BLOCKS"] = sensors.FLOW_BLOCKS
    out["FLOW_MIN_MATCHED_BLOCKS"] = sensors.FLOW_MIN_MATCHED_BLOCKS
    out["GROUND_VISIBLE_MIN_COS"] = sensors.GROUND_VISIBLE_MIN_COS
    out["FLOW_NOISE_MAX_DISTANCE_M"] = sensors.FLOW_NOISE_MAX_DISTANCE_M
    out["SONAR_SPIKE_MIN_OFFSET_M"] = sensors.SONAR_SPIKE_MIN_OFFSET_M
    out["FLOW_DEGRADE_MAX_QUALITY"] = sensors.FLOW_DEGRADE_MAX_QUALITY
    out["FLOW_DEGRADE_NOISE_GAIN"] = sensors.FLOW_DEGRADE_NOISE_GAIN
    out["SCHED_EPS"] = kernel._SCHED_EPS
    out["I_FACTOR_RATE_RAD_S"] = vehicle_fc.I_FACTOR_RATE_RAD_S
    return out


def check_build(mod: Any, source_digest: str | None) -> str | None:
    """Why the C module ``mod`` must not be used with this checkout, or ``None`` if it may."""
    built = getattr(mod, "SOURCE_SHA256", None)
    if source_digest is not None and built != source_digest:
        return (
            f"the C simulator kernel was built from a different {C_SOURCE.name} "
            f"(built {str(built)[:12]}, source {source_digest[:12]})"
        )
    compiled: dict[str, int | float] = dict(mod.layout())
    compiled.update(mod.SCALAR_CONSTANTS)
    expected = expected_layout()
    wrong = sorted(k for k in expected if compiled.get(k) != expected[k])
    if wrong:
        shown = ", ".join(f"{k}={compiled.get(k)!r} (Python {expected[k]!r})" for k in wrong[:3])
        return f"the C simulator kernel's constants differ from sim_backend/layout.py: {shown}"
    return None


def _import_c() -> ModuleType | None:
    try:
        from sim_backend import _cplant
    except ImportError:
        return None
    return _cplant


def _c_runner(mod: Any) -> RunSteps:
    c_run = mod.run_steps

    def run_steps(
        n: int, S: Any, I: Any, P: Any, FP: Any, FS: Any, D: Any, NRM: Any, OUT: Any, work: Any
    ) -> int:
        return int(c_run(n, S, I, P, FP, FS, D, NRM, OUT))

    return run_steps


def resolve(kernel: str | None = None) -> tuple[str, RunSteps]:
    """``(name, run_steps)`` for the requested kernel (see the module docstring)."""
    global _warned_fallback
    where = "kernel" if kernel is not None else KERNEL_ENV
    choice = kernel if kernel is not None else (os.environ.get(KERNEL_ENV) or "auto")
    choice = choice.strip().lower()
    if choice not in KERNELS:
        raise SimKernelError(f"must be one of {', '.join(KERNELS)}, got {choice!r}", where)
    if choice == "python":
        from sim_backend.kernel import run_steps

        return "python", run_steps
    mod = _import_c()
    if mod is None:
        if choice == "c":
            raise SimKernelError(
                f"the C simulator kernel is not built: {REBUILD_HINT}", "sim_backend._cplant"
            )
        if not _warned_fallback:
            _warned_fallback = True
            print(
                "flightstack: warning: C simulator kernel not built (no C compiler at install?); "
                f"using the slow Python reference: {REBUILD_HINT}",
                file=sys.stderr,
            )
        from sim_backend.kernel import run_steps

        return "python", run_steps
    problem = check_build(mod, source_sha256())
    if problem is not None:
        raise SimKernelError(f"{problem}: {REBUILD_HINT}", "sim_backend._cplant")
    return "c", _c_runner(mod)
