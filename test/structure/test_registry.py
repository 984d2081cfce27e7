"""The one node registry drives the runner and the composed container."""

from __future__ import annotations

import pytest
from ilc_ros.runner import registry


def test_separate_start_order() -> None:
    names = [s.executable for s in registry.separate_nodes("lockstep", record=True)]
    assert names[0] == registry.RECORDER and names[-1] == registry.MANAGER
    assert "sim_plant_node" in names
    hw = [s.executable for s in registry.separate_nodes("hardware", record=False)]
    assert "sim_plant_node" not in hw and registry.RECORDER not in hw
    assert len(hw) == 5


def test_composed_container_order() -> None:
    from ilc_ros.runner.composed import NODE_CLASSES

    sim = [c.__name__ for c in NODE_CLASSES("sim", True)]
    # PD and the mixer first (the critical path), the manager last
    assert sim == ["PdControllerNode", "EffortMixerNode", "IdControllerNode",
                   "IlcControllerNode", "SimPlantNode", "BagRecorderNode",
                   "IterationManagerNode"]
    hw = [c.__name__ for c in NODE_CLASSES("hardware", False)]
    assert hw == [n for n in sim if n not in ("SimPlantNode", "BagRecorderNode")]


def test_installed_console_scripts_match_the_registry() -> None:
    from importlib.metadata import entry_points

    eps = {e.name: e.value for e in entry_points(group="console_scripts")
           if e.value.startswith("ilc_ros.")}
    want = dict(s.split(" = ") for s in registry.console_scripts())
    assert eps == want


def test_unknown_executable_is_named() -> None:
    with pytest.raises(KeyError, match="no_such_node"):
        registry.node("no_such_node")
