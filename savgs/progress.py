"""Progress of the long steps (Tables 1-2, the Fig. 24 sweep, SIL and HIL runs) on stderr.

One job: one switch and one factory of tqdm bars. Bars show when stderr is a terminal, or when
``SAVGS_PROGRESS=1`` asks for them (``SAVGS_PROGRESS=0`` hides them); they are written to stderr
only, so ``--json`` output stays one object on stdout, and removed when their step ends.
"""

from __future__ import annotations

import os
import sys
from typing import Any

ENV_SWITCH = "SAVGS_PROGRESS"
REFRESH_S = 0.5        # at most two redraws a second: a 2-core VM shares its CPU with the run


def enabled() -> bool:
    """Bars on: ``SAVGS_PROGRESS`` set to anything but ``0``/empty, else when stderr is a terminal."""
    value = os.environ.get(ENV_SWITCH)
    if value is not None:
        return value not in ("", "0")
    return sys.stderr.isatty()


def bar(desc: str, total: float | None = None, unit: str = "it", **kwargs: Any) -> Any:
    """A tqdm bar on stderr (a disabled one when ``enabled()`` is false); use as a context manager."""
    from tqdm import tqdm  # loaded only by the commands that run long steps

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not enabled(), leave=False,
                mininterval=REFRESH_S, dynamic_ncols=True, **kwargs)
