"""RobotModel: the project's URDF against the vendor's numbers, and rigid-body identities."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from ilc_ros.core.errors import IlcModelError, IlcShapeError, IlcValueError
from ilc_ros.core.model.robot import RobotModel, resolve_package_uri

Sampler = Callable[[RobotModel, int, np.random.Generator], np.ndarray]

# FACTS.md "Check values" (Pinocchio 4.1, no-mesh URDF, g = -9.81 z), as printed there.
FACTS_MOVING_MASS = "0.514937"
FACTS_G0 = ("0.000000", "-0.438306", "-0.358842", "-0.063737")  # "0" there: 6 decimals
FACTS_M0_DIAG = ("7.592976e-03", "1.416304e-02", "5.567157e-03", "3.827102e-04")
FACTS_M0_OFFDIAG = {(1, 2): "6.612347e-03", (1, 3): "1.507770e-03", (2, 3): "1.188357e-03"}
# FACTS.md "Kinematics": limits [rad] and the velocity limit [rad/s].
FACTS_LOWER = (-math.pi, -1.5, -1.5, -1.7)
FACTS_UPPER = (math.pi, 1.5, 1.4, 1.97)


def agrees_to_printed_digits(value: float, printed: str) -> bool:
    """True if ``value`` rounds to ``printed``: within half a unit of its last digit."""
    mantissa = printed.lower().split("e")[0]
    exponent = int(printed.lower().split("e")[1]) if "e" in printed.lower() else 0
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    half_ulp = 0.5 * 10.0 ** (exponent - decimals)
    return abs(value - float(printed)) <= half_ulp * (1 + 1e-9)


def rel_err(x: np.ndarray, ref: np.ndarray) -> float:
    """Relative difference ``|x - ref| / |ref|`` in the max norm (``ref`` not all zero)."""
    return float(np.max(np.abs(x - ref)) / np.max(np.abs(ref)))


@pytest.fixture(scope="module")
def nomesh(reference_dir: Path, omx_joints: tuple[str, ...]) -> RobotModel:
    return RobotModel.from_urdf(reference_dir / "open_manipulator_x_arm_nomesh.urdf",
                                omx_joints)


@pytest.fixture(scope="module")
def vendor_urdf(reference_dir: Path) -> Path:
    path = reference_dir / "open_manipulator_x_vendor_generated.urdf"
    if not path.is_file():
        pytest.skip(f"vendor URDF not available: {path}")
    return path


# -- the project's URDF against the reference ---------------------------------------------
def test_project_urdf_matches_reference_at_random_configurations(
    omx: RobotModel, nomesh: RobotModel, rng: np.random.Generator, sample_q: Sampler
) -> None:
    assert omx.n == nomesh.n == 4
    np.testing.assert_array_equal(omx.lower, nomesh.lower)
    np.testing.assert_array_equal(omx.upper, nomesh.upper)
    worst = {"M": 0.0, "g": 0.0, "rnea": 0.0}
    for q in sample_q(omx, 100, rng):
        v = rng.uniform(-4.8, 4.8, 4)
        a = rng.uniform(-20.0, 20.0, 4)
        worst["M"] = max(worst["M"], rel_err(omx.mass_matrix(q), nomesh.mass_matrix(q)))
        worst["g"] = max(worst["g"], rel_err(omx.gravity(q), nomesh.gravity(q)))
        worst["rnea"] = max(worst["rnea"], rel_err(omx.rnea(q, v, a), nomesh.rnea(q, v, a)))
    assert max(worst.values()) < 1e-10, worst


@pytest.fixture(params=["project", "reference"])
def facts_model(request: pytest.FixtureRequest, omx: RobotModel) -> RobotModel:
    """The project's model always; the reference no-mesh model when it is available."""
    if request.param == "project":
        return omx
    return request.getfixturevalue("nomesh")


def test_facts_moving_mass(facts_model: RobotModel) -> None:
    assert agrees_to_printed_digits(facts_model.total_mass(), FACTS_MOVING_MASS), \
        facts_model.total_mass()


def test_facts_gravity_at_zero(facts_model: RobotModel) -> None:
    g0 = facts_model.gravity(np.zeros(4))
    for j, printed in enumerate(FACTS_G0):
        assert agrees_to_printed_digits(g0[j], printed), (j, g0[j], printed)


def test_facts_mass_matrix_at_zero(facts_model: RobotModel) -> None:
    m0 = facts_model.mass_matrix(np.zeros(4))
    for j, printed in enumerate(FACTS_M0_DIAG):
        assert agrees_to_printed_digits(m0[j, j], printed), (j, m0[j, j], printed)
    for (i, j), printed in FACTS_M0_OFFDIAG.items():
        assert agrees_to_printed_digits(m0[i, j], printed), (i, j, m0[i, j], printed)
        assert m0[j, i] == m0[i, j]


def test_facts_limits(omx: RobotModel) -> None:
    np.testing.assert_allclose(omx.lower, FACTS_LOWER, rtol=0, atol=1e-12)
    np.testing.assert_allclose(omx.upper, FACTS_UPPER, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(omx.velocity_limit, [4.8] * 4)


def test_printed_digits_helper_can_fail() -> None:
    assert agrees_to_printed_digits(7.5929764e-3, "7.592976e-03")
    assert not agrees_to_printed_digits(7.5929766e-3, "7.592976e-03")
    assert not agrees_to_printed_digits(-0.4383, "-0.438306")


# -- rigid-body identities -----------------------------------------------------------------
def test_gravity_is_rnea_at_rest(omx: RobotModel, rng: np.random.Generator,
                                 sample_q: Sampler) -> None:
    z = np.zeros(4)
    for q in sample_q(omx, 20, rng):
        np.testing.assert_allclose(omx.gravity(q), omx.rnea(q, z, z), rtol=0, atol=1e-13)


def test_rnea_inverts_aba(omx: RobotModel, rng: np.random.Generator, sample_q: Sampler) -> None:
    for q in sample_q(omx, 20, rng):
        v = rng.uniform(-4.8, 4.8, 4)
        tau = rng.uniform(-4.1, 4.1, 4)
        np.testing.assert_allclose(omx.rnea(q, v, omx.aba(q, v, tau)), tau, rtol=0,
                                   atol=1e-10)


def test_mass_matrix_symmetric_positive_definite_and_consistent_with_rnea(
    omx: RobotModel, rng: np.random.Generator, sample_q: Sampler
) -> None:
    z = np.zeros(4)
    for q in sample_q(omx, 20, rng):
        m = omx.mass_matrix(q)
        assert m.shape == (4, 4)
        np.testing.assert_array_equal(m, m.T)
        assert np.linalg.eigvalsh(m).min() > 0
        a = rng.uniform(-20.0, 20.0, 4)
        np.testing.assert_allclose(m @ a, omx.rnea(q, z, a) - omx.gravity(q), rtol=0,
                                   atol=1e-12)


def test_coriolis_term_is_quadratic_in_velocity(omx: RobotModel, rng: np.random.Generator,
                                                sample_q: Sampler) -> None:
    z = np.zeros(4)
    for q in sample_q(omx, 10, rng):
        v = rng.uniform(-2.0, 2.0, 4)
        c1 = omx.rnea(q, v, z) - omx.gravity(q)
        c2 = omx.rnea(q, 2 * v, z) - omx.gravity(q)
        np.testing.assert_allclose(c2, 4 * c1, rtol=0, atol=1e-12)


def test_scaled_by_one_equals_original(omx: RobotModel, rng: np.random.Generator,
                                       sample_q: Sampler) -> None:
    same = omx.scaled(1.0, 1.0)
    assert same is not omx and same.joints == omx.joints
    assert same.total_mass() == pytest.approx(omx.total_mass(), rel=1e-15)
    for q in sample_q(omx, 10, rng):
        v, a = rng.normal(size=4), rng.normal(size=4)
        np.testing.assert_allclose(same.rnea(q, v, a), omx.rnea(q, v, a), rtol=1e-14,
                                   atol=1e-16)
        np.testing.assert_allclose(same.mass_matrix(q), omx.mass_matrix(q), rtol=1e-14,
                                   atol=1e-18)


def test_scaled_by_two_doubles_everything(omx: RobotModel, rng: np.random.Generator,
                                          sample_q: Sampler) -> None:
    heavy = omx.scaled(2.0, 2.0)
    assert heavy.total_mass() == pytest.approx(2 * omx.total_mass(), rel=1e-14)
    for q in sample_q(omx, 10, rng):
        np.testing.assert_allclose(heavy.gravity(q), 2 * omx.gravity(q), rtol=1e-12,
                                   atol=1e-15)
        np.testing.assert_allclose(heavy.mass_matrix(q), 2 * omx.mass_matrix(q), rtol=1e-12,
                                   atol=1e-18)
        v, a = rng.normal(size=4), rng.normal(size=4)
        np.testing.assert_allclose(heavy.rnea(q, v, a), 2 * omx.rnea(q, v, a), rtol=1e-12,
                                   atol=1e-15)


def test_scaled_leaves_original_untouched(omx: RobotModel) -> None:
    before = omx.gravity(np.full(4, 0.3))
    omx.scaled(3.0, 0.5)
    np.testing.assert_array_equal(omx.gravity(np.full(4, 0.3)), before)


def test_scaled_inertia_only_keeps_gravity(omx: RobotModel) -> None:
    q = np.array([0.3, -0.4, 0.5, 0.2])
    only_rot = omx.scaled(1.0, 3.0)
    np.testing.assert_allclose(only_rot.gravity(q), omx.gravity(q), rtol=1e-13, atol=1e-16)
    assert np.any(np.abs(only_rot.mass_matrix(q) - omx.mass_matrix(q)) > 1e-6)


def test_payload_at_zero_adds_point_mass_lever_torque(omx: RobotModel) -> None:
    # At q = 0 link4/link5 are horizontal (+x). The end-effector frame lies, along x,
    # 0.024 + 0.124 + 0.126 m beyond joint2's axis, 0.124 + 0.126 beyond joint3's and
    # 0.126 beyond joint4's; joint1 is vertical. A point mass m there needs m g lever
    # of holding torque; a positive rotation about +y lowers a point at +x, so the sign
    # is that of g(0) (negative) on joints 2..4.
    m, grav = 0.1, 9.81
    loaded = omx.with_payload(m, "end_effector_link")
    assert loaded.total_mass() == pytest.approx(omx.total_mass() + m, abs=1e-15)
    dg = loaded.gravity(np.zeros(4)) - omx.gravity(np.zeros(4))
    levers = np.array([0.0, 0.024 + 0.124 + 0.126, 0.124 + 0.126, 0.126])
    np.testing.assert_allclose(dg, -m * grav * levers, rtol=0, atol=1e-12)


def test_payload_offset_in_frame_lengthens_lever(omx: RobotModel) -> None:
    m = 0.05
    base = omx.with_payload(m, "end_effector_link")
    ahead = omx.with_payload(m, "end_effector_link", com=(0.02, 0.0, 0.0))
    dg = ahead.gravity(np.zeros(4)) - base.gravity(np.zeros(4))
    np.testing.assert_allclose(dg, -m * 9.81 * np.array([0.0, 0.02, 0.02, 0.02]), atol=1e-12)


def test_payload_gravity_matches_frame_jacobian(omx: RobotModel, rng: np.random.Generator,
                                                sample_q: Sampler) -> None:
    # g(q) = dV/dq; a point mass m at p(q) adds m * J_p(q)^T * (-gravity).
    m = 0.0644
    loaded = omx.with_payload(m, "end_effector_link")
    model, data = omx.model.copy(), omx.model.createData()
    fid = model.getFrameId("end_effector_link")
    for q in sample_q(omx, 10, rng):
        jac = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        expected = m * jac.T @ -np.asarray(model.gravity.linear)
        np.testing.assert_allclose(loaded.gravity(q) - omx.gravity(q), expected, rtol=0,
                                   atol=1e-12)


def test_zero_payload_is_the_same_model(omx: RobotModel) -> None:
    assert omx.with_payload(0.0, "no_such_frame") is omx


def test_payload_unknown_frame_raises(omx: RobotModel) -> None:
    with pytest.raises(IlcModelError, match="no_such_frame"):
        omx.with_payload(0.1, "no_such_frame")


@pytest.mark.parametrize("order", [
    ("joint4", "joint3", "joint2", "joint1"),  # reversal (an involution)
    ("joint2", "joint4", "joint1", "joint3"),  # a 4-cycle: catches gather/scatter mix-ups
])
def test_joint_order_permutes_results(omx: RobotModel, project_urdf: Path,
                                      order: tuple[str, ...], rng: np.random.Generator,
                                      sample_q: Sampler) -> None:
    perm = np.array([omx.joints.index(j) for j in order])  # user order -> omx index
    other = RobotModel.from_urdf(project_urdf, order)
    assert other.joints == order
    np.testing.assert_array_equal(other.lower, omx.lower[perm])
    np.testing.assert_array_equal(other.upper, omx.upper[perm])
    for q in sample_q(omx, 10, rng):
        v, a, tau = rng.normal(size=4), rng.normal(size=4), rng.normal(size=4)
        np.testing.assert_allclose(other.rnea(q[perm], v[perm], a[perm]),
                                   omx.rnea(q, v, a)[perm], rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(other.gravity(q[perm]), omx.gravity(q)[perm], rtol=1e-13,
                                   atol=1e-15)
        np.testing.assert_allclose(other.aba(q[perm], v[perm], tau[perm]),
                                   omx.aba(q, v, tau)[perm], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(other.mass_matrix(q[perm]),
                                   omx.mass_matrix(q)[np.ix_(perm, perm)], rtol=1e-13,
                                   atol=1e-18)


# -- locked joints: the vendor's own URDF, prismatic fingers and mesh URIs ------------------
def test_vendor_urdf_loads_without_meshes(vendor_urdf: Path) -> None:
    assert "package://" in vendor_urdf.read_text()  # it does reference meshes
    full = pin.buildModelFromUrdf(str(vendor_urdf))  # dynamics only: meshes never opened
    assert full.nq == 6
    assert full.joints[full.getJointId("gripper_left_joint")].shortname() == "JointModelPY"


def test_vendor_urdf_listing_arm_joints_locks_gripper(
    vendor_urdf: Path, omx: RobotModel, omx_joints: tuple[str, ...],
    rng: np.random.Generator, sample_q: Sampler
) -> None:
    arm = RobotModel.from_urdf(vendor_urdf, omx_joints)
    assert arm.n == 4 and arm.model.nq == 4 and arm.model.nv == 4
    assert [n for n in arm.model.names][1:] == list(omx_joints)
    # Fingers locked at zero == the project's file, which fixes them at zero.
    assert arm.total_mass() == pytest.approx(omx.total_mass(), rel=1e-12)
    for q in sample_q(omx, 20, rng):
        v, a = rng.normal(size=4), rng.normal(size=4)
        assert rel_err(arm.rnea(q, v, a), omx.rnea(q, v, a)) < 1e-10
        assert rel_err(arm.mass_matrix(q), omx.mass_matrix(q)) < 1e-10


def test_vendor_urdf_can_keep_a_prismatic_finger(vendor_urdf: Path) -> None:
    five = RobotModel.from_urdf(vendor_urdf, ["joint1", "joint2", "joint3", "joint4",
                                              "gripper_left_joint"])
    assert five.n == 5
    assert five.lower[4] == pytest.approx(-0.011) and five.upper[4] == pytest.approx(0.02)
    m = five.mass_matrix(np.zeros(5))
    assert np.linalg.eigvalsh(m).min() > 0
    assert m[4, 4] == pytest.approx(1e-3, rel=1e-9)  # a 1 g finger sliding along y


# -- construction errors ---------------------------------------------------------------------
def test_missing_file_raises(tmp_path: Path, omx_joints: tuple[str, ...]) -> None:
    with pytest.raises(IlcModelError, match="no such URDF"):
        RobotModel.from_urdf(tmp_path / "absent.urdf", omx_joints)


@pytest.mark.parametrize("text", ["<robot name='x'><link name=", "not xml at all", "<foo/>"])
def test_garbage_urdf_raises(tmp_path: Path, omx_joints: tuple[str, ...], text: str,
                             capfd: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.urdf"
    bad.write_text(text)
    with pytest.raises(IlcModelError, match="cannot parse URDF") as info:
        RobotModel.from_urdf(bad, omx_joints)
    assert "\n" not in str(info.value)
    # The C++ parser's own console output is folded into the error, not left on stderr.
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize(("joints", "match"), [
    (["joint1", "joint2", "joint9"], "joint9"),
    (["joint1", "joint1"], "unique"),
    ([], "non-empty"),
])
def test_bad_joint_lists_raise(project_urdf: Path, joints: list[str], match: str) -> None:
    with pytest.raises(IlcModelError, match=match):
        RobotModel.from_urdf(project_urdf, joints)


def test_arrays_are_checked(omx: RobotModel) -> None:
    with pytest.raises(IlcShapeError):
        omx.rnea(np.zeros(3), np.zeros(4), np.zeros(4))
    with pytest.raises(IlcValueError):
        omx.gravity(np.array([0.0, np.nan, 0.0, 0.0]))


def test_package_uri_resolves_to_the_project_urdf(project_urdf: Path) -> None:
    path = resolve_package_uri("package://ilc_ros/urdf/open_manipulator_x.urdf")
    assert path.read_text() == project_urdf.read_text()
    with pytest.raises(IlcModelError, match="cannot resolve"):
        resolve_package_uri("package://ilc_ros/urdf/nope.urdf")


def test_relative_path_resolves_against_base_dir(project_urdf: Path) -> None:
    assert resolve_package_uri("urdf/open_manipulator_x.urdf", project_urdf.parents[1]) == \
        project_urdf.parents[1] / "urdf" / "open_manipulator_x.urdf"
