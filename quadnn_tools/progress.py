"""Progress bars of the ``quadnn`` commands: tqdm on stderr, off when stderr is not a terminal
or with ``--quiet`` (so pipes, logs and tests see none)."""

from __future__ import annotations

import sys
from typing import Any


def progress_bar(total: float | None, *, desc: str, unit: str, quiet: bool = False,
                 initial: float = 0) -> Any:
    """A ``tqdm`` bar of ``total`` ``unit`` (``None``: not known yet) on stderr (disabled:
    every call is a no-op)."""
    from tqdm import tqdm  # type: ignore[import-untyped]

    return tqdm(total=total, initial=initial, desc=desc, unit=unit, file=sys.stderr,
                dynamic_ncols=True, disable=True if quiet else None)


__all__ = ["progress_bar"]
