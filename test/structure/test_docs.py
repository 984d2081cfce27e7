"""The documents the code makes or bounds: the generated configuration reference, the
README's length, and the README's Python examples (run as shown)."""

from __future__ import annotations

import re
import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_configuration_doc_is_current() -> None:
    gen = runpy.run_path(str(ROOT / "scripts" / "gen_config_doc.py"))
    current = (ROOT / "docs" / "configuration.md").read_text()
    assert current == gen["render"](), \
        f"docs/configuration.md is not current with SCHEMA; regenerate it: {gen['COMMAND']}"


def test_configuration_doc_names_every_key() -> None:
    from ilc_ros.core.config.schema import SCHEMA

    text = (ROOT / "docs" / "configuration.md").read_text()
    missing = [f"{s}.{k}" for s, keys in SCHEMA.items() for k in keys
               if f"`{s}.{k}`" not in text]
    assert not missing


def test_readme_is_a_manual_of_at_most_250_lines() -> None:
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 250, f"README.md has {len(lines)} lines"


def _python_blocks() -> list[tuple[str, str]]:
    """The README's ```python blocks, each with the heading (## ...) it stands under."""
    blocks: list[tuple[str, str]] = []
    heading = ""
    text = (ROOT / "README.md").read_text()
    for m in re.finditer(r"^## ([^\n]+)$|^```python\n(.*?)^```$", text, flags=re.M | re.S):
        if m.group(1) is not None:
            heading = m.group(1).strip()
        else:
            blocks.append((heading, m.group(2)))
    return blocks


def test_readme_python_examples_run(monkeypatch: pytest.MonkeyPatch,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    """Every Python block of the README runs as shown, from the repository's root, and
    the API example prints what its comment says: the examples cannot rot."""
    blocks = _python_blocks()
    assert {"Your own arm", "Python API"} <= {h for h, _ in blocks}, blocks
    monkeypatch.chdir(ROOT)
    for heading, code in blocks:
        lines = code.splitlines()
        assert max(map(len, lines)) <= 99, f"README, {heading}: a line over 99 columns"
        exec(compile(code, f"README.md ({heading})", "exec"), {"__name__": "readme"})
        out = capsys.readouterr().out.splitlines()
        if heading == "Python API":
            assert len([s for s in lines if s.strip()]) <= 12, "keep the example short"
            assert [s.split()[0] for s in out] == ["0", "1", "2", "3"], out
            assert out[0].startswith("0 [0.0175") and out[3].startswith("3 [0.0061"), out
        if heading == "Your own arm":
            assert out and out[0].startswith("kp [2664.2"), out
