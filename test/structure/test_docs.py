"""The documents the code makes or bounds: the generated configuration reference, the
README's length."""

from __future__ import annotations

import runpy
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_configuration_doc_is_current() -> None:
    gen = runpy.run_path(str(ROOT / "scripts" / "gen_config_doc.py"))
    current = (ROOT / "docs" / "configuration.md").read_text()
    assert current == gen["render"](), \
        f"docs/configuration.md is not current with SCHEMA; regenerate it: {gen['COMMAND']}"


def test_configuration_doc_names_every_key() -> None:
    from ilc_ros.core.config import SCHEMA

    text = (ROOT / "docs" / "configuration.md").read_text()
    missing = [f"{s}.{k}" for s, keys in SCHEMA.items() for k in keys
               if f"`{s}.{k}`" not in text]
    assert not missing


def test_readme_is_a_manual_of_at_most_250_lines() -> None:
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 250, f"README.md has {len(lines)} lines"
