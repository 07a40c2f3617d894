"""The SUMO installation every simulation stage uses: its home folder (binaries and tools from the
``eclipse-sumo`` wheel), ``libsumo`` and the release they share.

Kept apart from networks, demand and the runner so that each of them can ask for SUMO without
importing the others.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path


def sumo_home() -> Path:
    """The ``eclipse-sumo`` wheel's SUMO_HOME: ``bin/`` (netgenerate, netconvert, duarouter), ``tools/``."""
    import sumo

    return Path(sumo.SUMO_HOME)


def import_libsumo():  # noqa: ANN201
    """``import libsumo`` without its import-time chatter: libsumo 1.28 prints a pyarrow-version
    warning to stdout when pyarrow is not the 23.x series it was built against."""
    with contextlib.redirect_stdout(io.StringIO()):
        import libsumo
    return libsumo


def sumo_version() -> str:
    return str(import_libsumo().__version__)
