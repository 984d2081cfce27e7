"""Configuration: schema, loading, overrides, and every bad-input case at two levels.

Each bad case is checked

* at the function level: :func:`load_config` (or :func:`validate_config` on the parsed
  dict) raises :class:`IlcConfigError` whose ``key`` is the offending key and whose
  message names it. Cases that need the URDF or the trajectory (a file that does not
  parse, a sine outside the joint limits, a Q-filter above Nyquist) can only be found
  when the objects are built, so for those the function level is
  :class:`~ilc_ros.core.sim.experiment.Experiment` and its factories, as
  :func:`~ilc_ros.runner.offline.run_offline` calls them;
* at the CLI level: ``run_experiment.py --mode offline`` exits with 2 and prints exactly
  one line on stderr naming the key and the value, and no traceback.
"""

from __future__ import annotations

import copy
import subprocess
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from ilc_ros.core.config.schema import (
    SCHEMA,
    apply_override,
    defaults,
    load_config,
    validate_config,
)
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.sim.experiment import Experiment

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "config" / "paper.yaml"
RunCli = Callable[..., subprocess.CompletedProcess[str]]


@dataclass(frozen=True)
class Bad:
    """One bad configuration.

    Attributes
    ----------
    edits : dict
        ``"section.key"`` (or ``"section"``) -> value, applied to config/paper.yaml.
        The value ``"@garbage"`` is replaced by the path of a garbage URDF.
    key : str
        The key the error must name.
    value : str
        Text of the offending value the message must contain.
    sets : tuple of str
        ``--set`` overrides.
    stage : str
        ``validate`` (caught by load_config) or ``build`` (caught building objects).
    text : str
        The file's text instead of a YAML dump (for unparseable files).
    """

    edits: dict[str, Any] = field(default_factory=dict)
    key: str = ""
    value: str = ""
    sets: tuple[str, ...] = ()
    stage: str = "validate"
    text: str | None = None
    reason: str = ""


CASES: dict[str, Bad] = {
    # -- the required cases --
    "unknown_key": Bad({"controller.kpp": 8.0}, "controller.kpp", "8.0", reason="unknown key"),
    "unknown_section": Bad({"actuator": {"gain": 1}}, "actuator", "{'gain': 1}",
                           reason="unknown section"),
    "vector_length": Bad({"controller.kp": [8.0, 8.0, 8.0]}, "controller.kp",
                         "[8.0, 8.0, 8.0]", reason="expected 4 numbers, got 3"),
    "negative_gain": Bad({"controller.kd": [0.1, -0.1, 0.1, 0.1]}, "controller.kd", "-0.1",
                         reason=">= 0"),
    "negative_gamma": Bad({"learning.gamma": -0.3}, "learning.gamma", "-0.3", reason="> 0"),
    "outside_joint_limits": Bad(
        {"trajectory.amplitude": [2.0943951023931953, 0.7853981633974483, 2.0,
                                  1.0471975511965976]},
        "trajectory.amplitude", "2.0", stage="build", reason="joint3 reaches"),
    "urdf_missing": Bad({"robot.urdf": "/nonexistent/dir/arm.urdf"}, "robot.urdf",
                        "/nonexistent/dir/arm.urdf", stage="build", reason="no such URDF"),
    "urdf_garbage": Bad({"robot.urdf": "@garbage"}, "robot.urdf", "garbage.urdf",
                        stage="build", reason="cannot parse URDF"),
    "wrong_type": Bad({"controller.velocity_cutoff": "fast"}, "controller.velocity_cutoff",
                      "'fast'", reason="expected a number"),
    "bad_choice": Bad({"learning.law": "foo"}, "learning.law", "'foo'", reason="one of"),
    "malformed_set": Bad(sets=("controller.kp",), key="--set", value="'controller.kp'",
                         reason="section.key=value"),
    # -- more of the same families --
    "malformed_set_path": Bad(sets=("kp=3",), key="--set", value="'kp=3'"),
    "set_bad_yaml": Bad(sets=("controller.kp=[1, 2",), key="controller.kp", value="[1, 2",
                        reason="not valid YAML"),
    "set_unknown_key": Bad(sets=("controller.gain=1",), key="controller.gain", value="1"),
    "set_wrong_length": Bad(sets=("controller.kp=[1, 2]",), key="controller.kp",
                            value="[1, 2]"),
    "float_for_int": Bad({"trial.iterations": 2.5}, "trial.iterations", "2.5",
                         reason="integer"),
    "bool_for_float": Bad({"trial.rate": True}, "trial.rate", "True", reason="number"),
    "nan_gain": Bad({"controller.kp": float("nan")}, "controller.kp", "nan",
                    reason="finite"),
    "rate_out_of_range": Bad({"trial.rate": 0.5}, "trial.rate", "0.5", reason=">= 1.0"),
    "zero_effort_limit": Bad({"robot.effort_limit": 0.0}, "robot.effort_limit", "0.0",
                             reason="> 0.0"),
    "gravity_length": Bad({"robot.gravity": [0.0, -9.81]}, "robot.gravity", "[0.0, -9.81]",
                          reason="expected 3 numbers"),
    "duplicate_joints": Bad({"robot.joints": ["joint1", "joint1", "joint3", "joint4"]},
                            "robot.joints", "'joint1', 'joint1'", reason="unique"),
    "unknown_joint": Bad({"robot.joints": ["joint1", "joint2", "joint3", "joint9"]},
                         "robot.joints", "'joint9'", stage="build",
                         reason="not in open_manipulator_x.urdf"),
    "section_not_mapping": Bad({"controller": 5}, "controller", "5", reason="mapping"),
    "seed_not_int": Bad({"seed": "abc"}, "seed.value", "'abc'", reason="integer"),
    "csv_without_file": Bad({"trajectory.kind": "csv"}, "trajectory.file", "''",
                            reason="needs a file"),
    "csv_file_missing": Bad({"trajectory.kind": "csv", "trajectory.file": "missing.csv"},
                            "trajectory.file", "missing.csv", stage="build",
                            reason="cannot read"),
    "q_cutoff_above_nyquist": Bad({"learning.law": "robust", "learning.q_cutoff": 600.0},
                                  "learning.q_cutoff", "600.0", stage="build",
                                  reason="Nyquist"),
    "payload_frame_unknown": Bad({"plant.payload_mass": 0.1, "plant.payload_frame": "nowhere"},
                                 "plant.payload_frame", "'nowhere'", stage="build"),
    "config_not_yaml": Bad(key="--config", value="config.yaml", text="robot: [unclosed\n",
                           reason="not valid YAML"),
    "config_not_mapping": Bad(key="--config", value="config.yaml", text="- 1\n- 2\n",
                              reason="mapping"),
}
REQUIRED = ("unknown_key", "unknown_section", "vector_length", "negative_gain",
            "outside_joint_limits", "urdf_missing", "urdf_garbage", "wrong_type", "bad_choice",
            "malformed_set")


def edited_paper(edits: dict[str, Any], garbage: Path) -> dict[str, Any]:
    raw = yaml.safe_load(PAPER.read_text())
    for path, value in edits.items():
        v = str(garbage) if value == "@garbage" else copy.deepcopy(value)
        if "." in path:
            sec, key = path.split(".")
            raw.setdefault(sec, {})[key] = v
        else:
            raw[path] = v
    return raw


def write_case(name: str, case: Bad, root: Path) -> Path:
    """The case's YAML file, in its own directory under ``root``."""
    d = root / name
    d.mkdir(parents=True, exist_ok=True)
    garbage = d / "garbage.urdf"
    garbage.write_text("<robot name='x'><link name=")
    path = d / "config.yaml"
    if case.text is not None:
        path.write_text(case.text)
    else:
        path.write_text(yaml.safe_dump(edited_paper(case.edits, garbage), sort_keys=False))
    return path


def build_everything(cfg: dict[str, Any]) -> None:
    """What run_offline builds before its first trial."""
    exp = Experiment(cfg, 0.1)
    exp.make_plant(), exp.make_pd(), exp.make_law(), exp.make_monitor()


def check_error(exc: IlcConfigError, case: Bad) -> None:
    assert exc.key == case.key
    msg = str(exc)
    assert msg.startswith(f"{case.key}="), msg
    assert case.value in msg, msg
    assert case.reason in msg, msg
    assert "\n" not in msg


# -- function level ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(CASES))
def test_bad_config_function_level(name: str, tmp_path: Path) -> None:
    case = CASES[name]
    path = write_case(name, case, tmp_path)
    if case.stage == "validate":
        with pytest.raises(IlcConfigError) as info:
            load_config(path, list(case.sets))
        check_error(info.value, case)
        if case.text is None and not case.sets:  # same answer on the parsed dict
            with pytest.raises(IlcConfigError) as info2:
                validate_config(yaml.safe_load(path.read_text()), path.parent)
            assert str(info2.value) == str(info.value)
    else:
        cfg = load_config(path, list(case.sets))  # valid as far as the schema goes
        with pytest.raises(IlcConfigError) as info:
            build_everything(cfg)
        check_error(info.value, case)


def test_required_cases_are_covered() -> None:
    assert set(REQUIRED) <= set(CASES)


# -- CLI level ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cli_results(tmp_path_factory: pytest.TempPathFactory, run_cli: RunCli
                ) -> dict[str, subprocess.CompletedProcess[str]]:
    """Every case through the CLI, run a few at a time (each start-up costs ~1 s)."""
    root = tmp_path_factory.mktemp("bad_configs")

    def run(name: str) -> subprocess.CompletedProcess[str]:
        case = CASES[name]
        path = write_case(name, case, root)
        args = ["--mode", "offline", "--config", path, "--iterations", "0", "--duration", "0.1",
                "--out", root / name / "out"]
        for s in case.sets:
            args += ["--set", s]
        return run_cli(*args)

    with ThreadPoolExecutor(max_workers=4) as pool:
        return dict(zip(CASES, pool.map(run, CASES), strict=True))


@pytest.mark.parametrize("name", list(CASES))
def test_bad_config_cli_level(name: str,
                              cli_results: dict[str, subprocess.CompletedProcess[str]]) -> None:
    case, res = CASES[name], cli_results[name]
    assert "Traceback" not in res.stderr and "Traceback" not in res.stdout, res.stderr
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = res.stderr.splitlines()
    assert len(lines) == 1, res.stderr
    line = lines[0]
    assert line.startswith(f"config error: {case.key}="), line
    assert case.value in line and case.reason in line, line


def test_cli_rejects_missing_config_file(tmp_path: Path, run_cli: RunCli) -> None:
    res = run_cli("--mode", "offline", "--config", tmp_path / "absent.yaml",
                       "--out", tmp_path / "out")
    assert res.returncode == 2
    assert res.stderr.splitlines() == [
        f"config error: --config='{tmp_path / 'absent.yaml'}': cannot read: "
        "No such file or directory"]


# -- good configurations -----------------------------------------------------------------------
def test_shipped_configs_load() -> None:
    for name in ("paper", "robust"):
        cfg = load_config(REPO / "config" / f"{name}.yaml")
        assert cfg.name == name
        doc = cfg.to_dict()
        assert set(SCHEMA) <= set(doc)
        for sec, keys in SCHEMA.items():
            if sec != "seed":
                assert set(doc[sec]) == set(keys), sec
        assert cfg.config_dir == str((REPO / "config").resolve())


def test_paper_config_holds_the_papers_numbers() -> None:
    cfg = load_config(PAPER)
    np.testing.assert_allclose(cfg.trajectory.amplitude,
                               [2 * np.pi / 3, np.pi / 4, np.pi / 4, np.pi / 3], rtol=1e-15)
    assert cfg.trajectory.omega.tolist() == [0.4, 0.6, 1.5, 1.0]
    assert cfg.controller.kp.tolist() == [8.0] * 4 and cfg.controller.kd.tolist() == [0.1] * 4
    assert cfg.learning.law == "paper" and cfg.learning.gamma == 0.3
    assert cfg.trial.iterations == 10 and cfg.trial.rate == 1000.0


def test_defaults_are_valid() -> None:
    cfg = validate_config({}).to_dict()
    d = defaults()
    assert cfg["seed"] == d["seed"] == 0
    for sec in SCHEMA:
        for k in SCHEMA[sec] if sec != "seed" else ():
            assert cfg[sec][k] == d[sec][k], f"{sec}.{k}"


def test_overrides_apply() -> None:
    cfg = load_config(PAPER, ["controller.kp=9", "seed=4", "learning.law=robust",
                              "plant.viscous=[0.1, 0.2, 0.3, 0.4]"])
    assert cfg.controller.kp.tolist() == [9.0] * 4  # a scalar broadcasts
    assert cfg.seed == 4
    assert cfg.learning.law == "robust"
    assert cfg.plant.viscous.tolist() == [0.1, 0.2, 0.3, 0.4]


def test_apply_override_creates_missing_section() -> None:
    raw: dict[str, Any] = {}
    apply_override(raw, "plant.substeps=8")
    assert raw == {"plant": {"substeps": 8}}


def test_vector_defaults_follow_the_joint_count(two_link_urdf: Path) -> None:
    cfg = validate_config({"robot": {"urdf": str(two_link_urdf),
                                     "joints": ["shoulder", "elbow"]}})
    assert cfg.controller.kp.tolist() == [8.0, 8.0]
    assert cfg.plant.viscous.tolist() == [0.0, 0.0]
    assert cfg.robot.gravity.tolist() == [0.0, 0.0, -9.81]  # vec3 stays 3 long


def test_relative_paths_resolve_against_the_config_file(
    tmp_path: Path, two_link_urdf: Path, write_yaml: Callable[[dict[str, Any], str], Path]
) -> None:
    (tmp_path / "arm.urdf").write_text(two_link_urdf.read_text())
    t = np.arange(0, 1.001, 0.01)
    rows = "\n".join(f"{x:.2f},{0.1 * np.sin(x):.12f},{0.2 * np.cos(x):.12f}" for x in t)
    (tmp_path / "traj.csv").write_text("time,shoulder,elbow\n" + rows + "\n")
    path = write_yaml({"robot": {"urdf": "arm.urdf", "joints": ["shoulder", "elbow"]},
                       "trajectory": {"kind": "csv", "file": "traj.csv", "smoothing": 0.0}},
                      "exp.yaml")
    exp = Experiment(load_config(path), 0.5)
    assert exp.model.joints == ("shoulder", "elbow")
    np.testing.assert_allclose(exp.ref.q[0], [0.0, 0.2], atol=1e-9)


def test_exponent_without_a_dot_is_a_number() -> None:
    # YAML 1.1 reads 1e-4 as a string; the schema takes it as the float it plainly is.
    from ilc_ros.core.config.schema import apply_override, validate_config

    raw: dict = {}
    apply_override(raw, "plant.sensor_noise=1e-4")
    assert validate_config(raw).plant.sensor_noise == 1e-4
    with pytest.raises(IlcConfigError, match=r"plant\.sensor_noise"):
        validate_config({"plant": {"sensor_noise": "1e-4x"}})


# -- the typed, frozen configuration ------------------------------------------------------------
def test_the_configuration_is_frozen_and_its_vectors_read_only() -> None:
    import dataclasses

    cfg = load_config(PAPER)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.learning.gamma = 0.5  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.trial = cfg.trial  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        cfg.controller.kp[0] = 1.0
    assert isinstance(cfg.robot.joints, tuple)
    assert cfg.controller.kp.dtype == np.float64 and cfg.controller.kp.shape == (4,)


def test_the_schema_is_the_sections_field_metadata() -> None:
    import dataclasses

    from ilc_ros.core.config.sections import SECTIONS

    for sec, cls in SECTIONS.items():
        assert [f.name for f in dataclasses.fields(cls)] == list(SCHEMA[sec]), sec
        assert all(f.metadata["key"] is SCHEMA[sec][f.name] for f in dataclasses.fields(cls))
    assert set(SCHEMA) == {*SECTIONS, "seed"}


def test_a_configuration_round_trips_through_its_record() -> None:
    cfg = load_config(PAPER, ["learning.gamma=0.2", "seed=7"])
    back = validate_config(cfg.to_dict())
    assert back.to_dict() == cfg.to_dict()
    assert back.config_dir == cfg.config_dir and back.seed == 7


def test_derived_values_are_properties() -> None:
    cfg = load_config(PAPER, ["trial.rate=500.0", "trial.duration=2.0", "trial.run_up=0.5"])
    assert cfg.period_ns == 2_000_000 and cfg.period == pytest.approx(1 / 500.0)
    assert cfg.knot_ns == 10_000_000 and cfg.n_joints == 4
    assert (cfg.n_samples, cfg.scored_from) == (1250, 250)
    assert cfg.samples(1.0) == (750, 250)


def test_replace_and_override_are_checked_like_a_file() -> None:
    cfg = load_config(PAPER)
    new = cfg.replace(learning={"gamma": 0.5}, name="other")
    assert (new.learning.gamma, new.name, cfg.learning.gamma) == (0.5, "other", 0.3)
    assert cfg.override("controller.kp=2").controller.kp.tolist() == [2.0] * 4
    with pytest.raises(IlcConfigError, match=r"learning\.gamma"):
        cfg.replace(learning={"gamma": -1.0})
    with pytest.raises(IlcConfigError, match=r"learning\.gama"):
        cfg.override("learning.gama=1")
