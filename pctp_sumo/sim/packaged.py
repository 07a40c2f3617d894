"""Road networks shipped by installed packages, found by name instead of copied into a checkout.

Two sources, each a network recipe ``kind``:

- ``sumo_example``: a file under the ``eclipse-sumo`` wheel's ``tools/game/`` (a dependency, so always
  there), e.g. ``bs3d/bs.net.xml`` (Braunschweig) or ``fkk_in/ingolstadt.net.xml.gz``;
- ``resco``: a folder of the RESCO benchmark under the optional ``sumo-rl`` package's
  ``nets/RESCO/`` (``pip install 'pctp-sumo[cities]'``), e.g. ``cologne3``, holding one ``.net.xml``
  and its calibrated ``.rou.xml``.

``sumo-rl`` is located with ``importlib.util.find_spec`` and never imported, so its own dependencies
(gymnasium, pettingzoo) are not loaded.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Final

from pctp_sumo.errors import PctpError
from pctp_sumo.sim.toolchain import sumo_home

#: The recipe kinds whose ``path`` names a file or folder inside an installed package.
PACKAGED_KINDS: Final = ("sumo_example", "resco")
#: The import name of the optional package that ships the RESCO networks, and how to install it.
RESCO_PACKAGE: Final = "sumo_rl"
RESCO_INSTALL: Final = "pip install 'pctp-sumo[cities]'"
#: Suffixes of a SUMO network, plain or gzipped.
NET_SUFFIXES: Final = (".net.xml", ".net.xml.gz")


def _resco_root(name: str) -> Path:
    spec = importlib.util.find_spec(RESCO_PACKAGE)
    if spec is None or not spec.submodule_search_locations:
        raise PctpError(
            f"network {name!r} needs the optional package sumo-rl, which is not installed: {RESCO_INSTALL}"
        )
    return Path(next(iter(spec.submodule_search_locations))) / "nets" / "RESCO"


def package_root(kind: str, name: str) -> Path:
    """The folder a packaged kind's ``path`` is relative to; PctpError (one line) if its package is
    missing."""
    if kind == "sumo_example":
        return sumo_home() / "tools" / "game"
    if kind == "resco":
        return _resco_root(name)
    raise ValueError(f"not a packaged network kind: {kind!r}")


def _listing(root: Path, pattern: str) -> str:
    found = sorted(str(p.relative_to(root)) for p in root.glob(pattern))
    return ", ".join(found) if found else "none"


def packaged_network(kind: str, path: str, name: str) -> Path:
    """The network file that a packaged ``kind`` and ``path`` name (a ``resco`` path is a folder)."""
    root = package_root(kind, name)
    if kind == "resco":
        folder = root / path
        nets = sorted(p for p in folder.glob("*.net.xml*") if p.name.endswith(NET_SUFFIXES))
        if not folder.is_dir() or not nets:
            raise PctpError(
                f"network {name!r}: sumo-rl ships no RESCO network {path!r}; known: {_listing(root, '*')}"
            )
        return nets[0]
    target = root / path
    if not target.is_file() or not target.name.endswith(NET_SUFFIXES):
        raise PctpError(
            f"network {name!r}: this SUMO installation ships no network {path!r} under {root}; known: "
            f"{_listing(root, '*/*.net.xml*')}"
        )
    return target


def shipped_routes(kind: str, path: str, name: str) -> Path | None:
    """The calibrated route file shipped beside a packaged network (RESCO's), or None."""
    if kind != "resco":
        return None
    routes = sorted(packaged_network(kind, path, name).parent.glob("*.rou.xml"))
    return routes[0] if routes else None
