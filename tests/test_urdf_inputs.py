"""URDFs given by path: every defect one impactid line naming the file (nothing of the C++ parsers on stderr),
meshes only from the robot's own package, package:// resolved as ROS does, any joint count in every command."""

from __future__ import annotations

import numpy as np
import pytest

from impactid.cli import main
from impactid.io.log import Log

from urdfs import chain_urdf

CHAIN = chain_urdf(3)


def run_fd(capfd, *args):
    """The CLI in-process with file-descriptor capture (what a C++ library prints shows up too)."""
    try:
        code = main(list(args))
    except SystemExit as exc:
        code = exc.code
    out = capfd.readouterr()
    return code, out.out, out.err


DEFECTS = {
    "duplicate_link": (CHAIN.replace('<link name="l2">', '<link name="l1"/>\n  <link name="l2">'), "link 'l1' is defined twice"),
    "duplicate_joint": (CHAIN.replace('<joint name="j2"', '<joint name="j1"'), "joint 'j1' is defined twice"),
    "nan_axis": (CHAIN.replace('<axis xyz="0 1 0"/>', '<axis xyz="nan 1 0"/>'), "joint 'j2': axis xyz = 'nan 1 0'"),
    "zero_axis": (CHAIN.replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'), "joint 'j2' has axis 0 0 0"),
    "short_origin": (CHAIN.replace('<origin xyz="0 0 0.3"/>', '<origin xyz="0 0"/>', 1), "origin xyz = '0 0'"),
    "word_origin": (CHAIN.replace('<origin xyz="0 0 0.3"/>', '<origin xyz="0 zero 0.3"/>', 1), "origin xyz"),
    "nan_mass": (CHAIN.replace('<mass value="3.0"/>', '<mass value="nan"/>', 1), "link 'l1': mass = 'nan'"),
    "negative_mass": (CHAIN.replace('<mass value="3.0"/>', '<mass value="-2"/>', 1), "mass -2 kg"),
    "inf_inertia": (CHAIN.replace('ixx="0.03"', 'ixx="inf"', 1), "inertia ixx"),
    "missing_parent": (CHAIN.replace('<parent link="l1"/>', '<parent link="nope"/>'), "parent link 'nope', which the URDF does not define"),
    "two_parents": (CHAIN.replace('<child link="l3"/>', '<child link="l2"/>'), "is the child of two joints"),
    "unknown_type": (CHAIN.replace('type="revolute"', 'type="hinge"', 1), "type 'hinge'"),
    "floating": (CHAIN.replace('type="revolute"', 'type="floating"', 1), "is floating"),
    "xacro": (CHAIN.replace('<robot name="chain">', '<robot name="chain" xmlns:xacro="http://www.ros.org/wiki/xacro">\n'
                            '  <xacro:property name="len" value="0.3"/>').replace('length="0.3"', 'length="${len}"'),
              "is a xacro file"),
    "prismatic_last": (chain_urdf(3, joint={3: 'type="prismatic"'}), "joint 'j3' is prismatic"),
    "prismatic_middle": (chain_urdf(3, joint={2: 'type="prismatic"'}), "joint 'j2' is prismatic"),
    "inverted_limits": (CHAIN.replace('lower="-3" upper="3"', 'lower="3" upper="-3"', 1), "limit lower 3 > upper -3"),
    "no_limit": (CHAIN.replace('<limit lower="-3" upper="3" effort="300" velocity="3"/>', '', 1), "is revolute without a <limit>"),
    "no_effort": (CHAIN.replace('effort="300" ', '', 1), "its <limit> has no effort"),
    "no_inertia": (CHAIN.replace('<inertia ixx="0.03" iyy="0.03" izz="0.005" ixy="0" ixz="0" iyz="0"/>', '', 1),
                   "its <inertial> has no <inertia>"),
    "no_robot_name": (CHAIN.replace('<robot name="chain">', '<robot>'), "the <robot> element has no name"),
    "mesh_etc_passwd": (CHAIN.replace('<cylinder radius="0.04" length="0.3"/>', '<mesh filename="/etc/passwd"/>', 1),
                        "mesh '/etc/passwd' lies outside the URDF's package"),
    "mesh_dotdot": (CHAIN.replace('<cylinder radius="0.04" length="0.3"/>', '<mesh filename="../../../../etc/passwd"/>', 1),
                    "mesh '../../../../etc/passwd' lies outside"),
    "mesh_file_url": (CHAIN.replace('<cylinder radius="0.04" length="0.3"/>', '<mesh filename="file:///etc/passwd"/>', 1),
                      "lies outside"),
    "mesh_not_a_mesh": (CHAIN.replace('<cylinder radius="0.04" length="0.3"/>', '<mesh filename="notes.txt"/>', 1),
                        "mesh 'notes.txt' is not a mesh file"),
    "mesh_missing": (CHAIN.replace('<cylinder radius="0.04" length="0.3"/>', '<mesh filename="meshes/gone.stl"/>', 1),
                     "collision mesh 'meshes/gone.stl' does not exist"),
    "unknown_package": (CHAIN.replace('<cylinder radius="0.04" length="0.3"/>',
                                      '<mesh filename="package://nowhere_pkg/meshes/x.stl"/>', 1),
                        "package 'nowhere_pkg' of mesh"),
}


@pytest.mark.parametrize("case", sorted(DEFECTS))
@pytest.mark.parametrize("command", ["simulate", "identify", "speed"])
def test_a_defective_urdf_is_one_impactid_line_naming_the_file(case, command, tmp_path, capfd, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    text, needle = DEFECTS[case]
    urdf = tmp_path / f"{case}.urdf"
    urdf.write_text(text)
    (tmp_path / "notes.txt").write_text("not a mesh")
    log = tmp_path / "run.csv"
    n = 50
    Log(t=np.arange(n) * 1e-3, q=np.zeros((n, 3)), qd=np.zeros((n, 3)), tau_m=np.zeros((n, 3))).save(log)
    args = {"simulate": ["simulate", "--robot", str(urdf), "--scenario", "impact", "--out", str(tmp_path / "s.csv")],
            "identify": ["identify", str(log), "--robot", str(urdf)],
            "speed": ["speed", "--robot", str(urdf), "--repeats", "1"]}[command]
    code, out, err = run_fd(capfd, *args)
    assert code == 2 and out == "", (out, err)
    assert err.count("\n") == 1 and err.startswith("impactid: error: "), err  # nothing of urdfdom's output
    assert f"{case}.urdf" in err and needle in err, err
    assert not (tmp_path / "s.csv").exists()


def test_ee_at_the_root_and_an_unknown_ee_are_named(tmp_path, capfd):
    urdf = tmp_path / "chain.urdf"
    urdf.write_text(CHAIN)
    code, _, err = run_fd(capfd, "simulate", "--robot", str(urdf), "--ee", "base", "--out", str(tmp_path / "s.csv"))
    assert code == 2 and "no movable joint between the root link and --ee 'base'" in err and "--link" not in err, err
    code, _, err = run_fd(capfd, "simulate", "--robot", str(urdf), "--ee", "nope", "--out", str(tmp_path / "s.csv"))
    assert code == 2 and "no link named 'nope' (--ee)" in err, err


def test_a_prismatic_joint_off_the_chosen_chain_is_locked_by_naming_the_end_link(tmp_path, capfd):
    urdf = tmp_path / "gripper.urdf"
    urdf.write_text(chain_urdf(4, joint={4: 'type="prismatic"'}))
    code, _, err = run_fd(capfd, "simulate", "--robot", str(urdf), "--ee", "l3", "--scenario", "impact",
                          "--out", str(tmp_path / "s.csv"))
    assert code == 0, err
    assert Log.load(tmp_path / "s.csv").n_joints == 3


def _box_stl(path):
    import trimesh

    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.creation.box(extents=[0.05, 0.05, 0.3]).export(path)


def test_package_urls_resolve_through_the_standard_layout_and_ros_package_path(tmp_path, monkeypatch):
    from impactid.model.geometry import robot_surfaces
    from impactid.robots import get_robot

    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    pkg = tmp_path / "ws" / "src" / "my_arm"
    _box_stl(pkg / "meshes" / "link.stl")
    (pkg / "urdf").mkdir()
    mesh = '<mesh filename="package://my_arm/meshes/link.stl"/>'
    urdf = pkg / "urdf" / "arm.urdf"
    urdf.write_text(CHAIN.replace('<cylinder radius="0.04" length="0.3"/>', mesh))
    spec = get_robot(str(urdf))
    assert str(pkg / "meshes" / "link.stl") in spec.urdf() and "urdf/meshes" not in spec.urdf()
    assert all(s is not None for s in robot_surfaces(spec))
    elsewhere = tmp_path / "elsewhere.urdf"  # not inside the package: found through ROS_PACKAGE_PATH
    elsewhere.write_text(urdf.read_text())
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ws" / "src"))
    assert str(pkg / "meshes" / "link.stl") in get_robot(str(elsewhere)).urdf()
    escape = tmp_path / "escape.urdf"  # a package path that climbs out of its package
    escape.write_text(CHAIN.replace('<cylinder radius="0.04" length="0.3"/>',
                                    '<mesh filename="package://my_arm/../../../../etc/passwd"/>'))
    from impactid.robots import RobotError

    with pytest.raises(RobotError, match="lies outside"):
        get_robot(str(escape))


def test_a_mesh_link_pointing_out_of_the_package_is_refused(tmp_path):
    from impactid.robots import RobotError, get_robot

    pkg = tmp_path / "arm"
    _box_stl(tmp_path / "outside" / "x.stl")
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "meshes" / "link.stl").symlink_to(tmp_path / "outside" / "x.stl")
    urdf = pkg / "arm.urdf"
    urdf.write_text(CHAIN.replace('<cylinder radius="0.04" length="0.3"/>', '<mesh filename="meshes/link.stl"/>'))
    with pytest.raises(RobotError, match="lies outside the URDF's package"):
        get_robot(str(urdf))


def test_a_log_simulated_by_one_path_is_accepted_by_another_when_the_hash_matches(tmp_path, capsys, monkeypatch):
    from conftest import call

    (tmp_path / "robots").mkdir()
    urdf = tmp_path / "robots" / "six.urdf"
    urdf.write_text(chain_urdf(6))
    monkeypatch.chdir(tmp_path / "robots")
    assert call(capsys, "simulate", "--robot", "six.urdf", "--scenario", "impact", "--out", str(tmp_path / "six.csv"))[0] == 0
    monkeypatch.chdir(tmp_path)
    for path in ("robots/six.urdf", str(urdf), "./robots/../robots/six.urdf"):
        code, out, err = call(capsys, "identify", "six.csv", "--robot", path)
        assert code == 0 and "collision event" in out, (path, err)
    other = tmp_path / "other.urdf"
    other.write_text(chain_urdf(6, mass=2.0))
    code, _, err = call(capsys, "identify", "six.csv", "--robot", str(other))
    assert code == 2 and "urdf_sha256 differs" in err, err


@pytest.mark.parametrize("n", [1, 2, 6])
def test_speed_runs_on_any_joint_count(n, tmp_path, capsys):
    from conftest import call

    urdf = tmp_path / f"chain{n}.urdf"
    urdf.write_text(chain_urdf(n))
    code, out, err = call(capsys, "speed", "--robot", str(urdf), "--estimator", "momentum", "--repeats", "1")
    assert code == 0, err
    if n < 6:
        assert "needs a link with 6 joints upstream" in out and f"chain{n}.urdf has {n}" in out
    else:
        assert "line of action:" in out and "contact particle filter:" in out


def test_a_one_joint_model_keeps_its_shapes():
    from impactid.model import nominal_model
    from impactid.robots import get_robot
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        urdf = Path(d) / "one.urdf"
        urdf.write_text(chain_urdf(1))
        model = nominal_model(get_robot(str(urdf)))
    q, batch = np.zeros(1), np.zeros((4, 1))
    assert model.mass_matrix(q).shape == (1, 1) and model.mass_matrix(batch).shape == (4, 1, 1)
    assert model.frame_jacobian(batch, 1).shape == (4, 6, 1) and model.frame_jacobian(q, 1).shape == (6, 1)
    assert model.regressor(q, q, q).shape == (1, 10) and model.linear_momentum_jacobian(q).shape == (3, 1)
