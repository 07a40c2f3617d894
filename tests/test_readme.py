"""The README's Python example runs as written (on a small dataset in place of data/demo), and the
README stays a short manual whose setup blocks .ci/run can read."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_python_example_runs(tmp_path: Path, write_dataset, monkeypatch) -> None:
    data = write_dataset(tmp_path / "demo", {"val": 4})
    monkeypatch.setenv("PCTP_SUMO_CACHE", str(tmp_path / "cache"))
    code = re.search(r"```python\n(.*?)```", README.read_text(), re.S).group(1)
    assert '"data/demo"' in code
    scope: dict = {}
    exec(compile(code.replace('"data/demo"', repr(str(data))), "README.md", "exec"), scope)
    assert len(scope["val"]) == 4
    assert tuple(scope["pred"].loc.shape[1:]) == (6, 60, 2)
    assert float(scope["loss"]) > 0


def test_the_readme_is_a_short_manual_with_both_setup_blocks() -> None:
    text = README.read_text()
    assert len(text.splitlines()) <= 250
    for block in ("setup:install", "setup:test"):
        assert f"<!-- {block} -->\n```\n" in text and f"<!-- /{block} -->" in text
