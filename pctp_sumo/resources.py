"""Files that ship inside the package, usable by name: dataset recipes (``pctp_sumo/recipes/``,
``--recipe long12s``) and sweep specs (``pctp_sumo/specs/``, ``pctp-sumo sweep smoke``).

A reference is a name when it has no ``.toml`` suffix, no path separator and no file of that name
exists; otherwise it is a path, as before. The repository's ``datasets/*.toml`` and ``eval/*.toml``
are links to these files, so there is one copy of each.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Final

from pctp_sumo.errors import PctpError

RECIPES_PACKAGE: Final = "pctp_sumo.recipes"
SPECS_PACKAGE: Final = "pctp_sumo.specs"
TOML_SUFFIX: Final = ".toml"


@dataclass(frozen=True)
class Kind:
    """A kind of named file: the package that holds them and what a message calls one."""

    package: str
    what: str


RECIPE = Kind(RECIPES_PACKAGE, "recipe")
SPEC = Kind(SPECS_PACKAGE, "sweep spec")


def _folder(kind: Kind) -> Path:
    return Path(str(resources.files(kind.package)))


def names(kind: Kind) -> list[str]:
    """The names the package ships, sorted."""
    return sorted(p.stem for p in _folder(kind).glob(f"*{TOML_SUFFIX}"))


def is_name(ref: str | Path) -> bool:
    text = str(ref)
    return not text.endswith(TOML_SUFFIX) and "/" not in text and not Path(text).exists()


def resolve(kind: Kind, ref: str | Path) -> Path:
    """The file ``ref`` stands for: a shipped file for a name, else ``ref`` as a path."""
    if not is_name(ref):
        return Path(ref)
    path = _folder(kind) / f"{ref}{TOML_SUFFIX}"
    if not path.is_file():
        raise PctpError(
            f"unknown {kind.what} {str(ref)!r}; shipped: {', '.join(names(kind))} "
            f"(or give a path to a {TOML_SUFFIX} file)"
        )
    return path


def _first_sentence(text: str, limit: int = 100) -> str:
    text = " ".join(text.split())
    end = re.search(r"\.(\s|$)", text)
    text = text[: end.start()] if end else text
    return text if len(text) <= limit else text[: limit - 1].rstrip() + "…"


def first_comment(path: Path) -> str:
    """The first sentence of a file's leading ``#`` comment (its description), or ''."""
    lines = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    return _first_sentence(" ".join(lines))


def _sizes(data: dict) -> str:
    sizes = data.get("scenarios")
    if not isinstance(sizes, dict):
        return ""
    named = [k for k in ("train", "val", "test", "dev") if isinstance(sizes.get(k), int) and sizes[k]]
    return f" [{'/'.join(str(sizes[k]) for k in named)} {'/'.join(named)}]" if named else ""


def describe(kind: Kind) -> list[tuple[str, str]]:
    """(name, one line) for each shipped file: a spec's ``title``, a recipe's first comment sentence
    and its split sizes."""
    out = []
    for name in names(kind):
        path = _folder(kind) / f"{name}{TOML_SUFFIX}"
        line = first_comment(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError:
            data = {}
        if kind is SPEC and isinstance(data.get("title"), str):
            line = data["title"]
        elif kind is RECIPE:
            line += _sizes(data)
        out.append((name, line))
    return out
