"""One home per constant: the package spells no fact of ``pctp_sumo/constants.py`` out again.

Scanned with ``ast`` over every module but ``constants.py``: a name of ``constants`` bound to a
literal again, a run-folder or dataset file name as a bare string, the headline metric list as a bare
tuple, AV2's 50 observed steps as a bare default of a history length, a step length as a bare 0.1.
"""

from __future__ import annotations

import ast
from pathlib import Path

from pctp_sumo import constants

PACKAGE = Path(constants.__file__).resolve().parent

FILE_NAMES = {
    v
    for k, v in vars(constants).items()
    if k.isupper()
    and isinstance(v, str)
    and (k.endswith("_FILE") or k.endswith("_CHECKPOINT") or k == "CHECKPOINT_DIR")
}
CONSTANT_NAMES = {k for k in vars(constants) if k.isupper()}


def bare_literals(source: str) -> list[str]:
    """What in ``source`` restates a constant (one entry per finding, with its line)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names = {t.id for t in targets if isinstance(t, ast.Name)}
            if names & CONSTANT_NAMES and isinstance(node.value, ast.Constant):
                found.append(f"{node.lineno}: {sorted(names & CONSTANT_NAMES)} defined again")
            if any("STEP_S" in n for n in names) and isinstance(node.value, ast.Constant):
                found.append(f"{node.lineno}: a step length as a literal")
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in FILE_NAMES:
            found.append(f"{node.lineno}: {node.value!r} spelled out")
        if isinstance(node, ast.Tuple | ast.List) and all(isinstance(e, ast.Constant) for e in node.elts):
            if set(constants.HEADLINE_METRICS) <= {e.value for e in node.elts}:
                found.append(f"{node.lineno}: the headline metric list spelled out")
        if isinstance(node, ast.arguments):
            pos = node.posonlyargs + node.args
            pairs = list(zip(pos[len(pos) - len(node.defaults) :], node.defaults))
            pairs += [(a, d) for a, d in zip(node.kwonlyargs, node.kw_defaults) if d is not None]
            for arg, default in pairs:
                if _is_history(arg.arg) and isinstance(default, ast.Constant) and default.value == 50:
                    found.append(f"{default.lineno}: {arg.arg} = 50")
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and _is_history(node.target.id)
        ):
            if isinstance(node.value, ast.Constant) and node.value.value == constants.AV2_HISTORY_STEPS:
                found.append(f"{node.lineno}: {node.target.id} = 50")
    return found


def _is_history(name: str) -> bool:
    return "history" in name or "observed" in name


def test_the_package_restates_no_constant() -> None:
    hits = [
        f"{p.relative_to(PACKAGE.parent)}:{hit}"
        for p in sorted(PACKAGE.rglob("*.py"))
        if p.name != "constants.py"
        for hit in bare_literals(p.read_text())
    ]
    assert not hits, hits


def test_the_scan_finds_each_kind() -> None:
    source = """
STEP_S = 0.1
path = out / "log.csv"
METRICS = ("minADE_6", "minFDE_6", "brier_minFDE_6", "MR_6")
def f(num_history: int = 50): ...
class C:
    num_observed: int = 50
"""
    assert len(bare_literals(source)) == 6, bare_literals(source)


def test_the_scan_leaves_uses_of_the_constants_alone() -> None:
    source = """
from pctp_sumo.constants import RUN_LOG_FILE, HEADLINE_METRICS, AV2_HISTORY_STEPS
path = out / RUN_LOG_FILE
def f(num_history: int = AV2_HISTORY_STEPS, batch: int = 50): ...
"""
    assert bare_literals(source) == []
