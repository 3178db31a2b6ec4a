"""``flightstack check MISSION.yaml...``: validate mission files without flying.

Prints ``OK <path>`` on standard output for each valid file and the one-line
``FILE:LINE: KEY: problem`` on standard error for each invalid one. Exit code 0 when every
file is valid, 2 otherwise (docs/contracts.md#exit-codes). The only I/O here is reading the files and
printing. The checks are ``schema.load_mission``'s and then the ones ``flightstack run`` makes
before it opens the backend (``flightstack.runtime.run.preflight``: the flight's components
for the backend, e.g. controller overrides, supervisor parameters, the simulator's
configuration), so a mission that passes here is not refused by ``run`` before flying.
"""

from __future__ import annotations

import sys
from typing import TextIO

from flightstack.core.errors import ConfigError
from flightstack.mission.schema import load_mission

EXIT_OK = 0
EXIT_INVALID = 2


def check_main(
    paths: list[str], *, backend: str = "sim", out: TextIO | None = None, err: TextIO | None = None
) -> int:
    """Validate mission files.

    Parameters
    ----------
    paths : list of str
        mission files
    backend : str
        the backend ``run`` would fly them on (``--backend``; default the simulator)
    out, err : text streams, optional
        where ``OK`` lines and errors go (default: stdout, stderr)

    Returns
    -------
    int
        0 when every file is valid, 2 otherwise (also for no files)
    """
    out = out if out is not None else sys.stdout
    err = err if err is not None else sys.stderr
    if not paths:
        print("flightstack check: no mission files given", file=err)
        return EXIT_INVALID
    # the runtime's own validation path, imported here: mission/ stays free of the runtime
    from flightstack.runtime.backends import parse_backend_uri
    from flightstack.runtime.run import preflight

    try:
        uri = parse_backend_uri(backend)
    except ConfigError as exc:
        print(f"flightstack check: {exc}", file=err)
        return EXIT_INVALID
    code = EXIT_OK
    for path in paths:
        try:
            preflight(load_mission(path), uri)
        except ConfigError as exc:
            print(str(exc), file=err)
            code = EXIT_INVALID
        else:
            print(f"OK {path}", file=out)
    return code
