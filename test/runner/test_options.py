"""The runner's flags: the layout a run gets when it names none."""

from __future__ import annotations

import pytest
from ilc_ros.runner.options import default_layout, parse_args


def test_a_run_that_names_no_layout_leaves_it_to_the_mode() -> None:
    assert parse_args(["--config", "x.yaml"]).processes is None
    assert default_layout("realtime") == "composed"  # the only one that holds 1 kHz here
    assert default_layout("hardware") == "composed"  # feedback closed in time, one process
    for mode in ("lockstep", "offline"):
        assert default_layout(mode) == "separate"


@pytest.mark.parametrize("layout", ["separate", "composed"])
def test_a_named_layout_is_kept(layout: str) -> None:
    opts = parse_args(["--config", "x.yaml", "--mode", "realtime", "--processes", layout])
    assert opts.processes == layout
