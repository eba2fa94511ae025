"""The robots impactid knows by name, and any URDF by path.

=========  ====  ========================================================  ===============  =============
name       DoF   source                                                    licence          torque sensing
=========  ====  ========================================================  ===============  =============
planar3    3     generated from the paper's Table 2 (:mod:`impactid.robots.planar_arm`)  MIT (impactid)   motor current
panda      7     example-robot-data ``panda_description`` (franka_ros)      Apache-2.0       joint torque
iiwa       7     pybullet_data ``kuka_iiwa/model.urdf`` (a demo model)      zlib (bullet3)   joint torque
ur5        6     example-robot-data ``ur_description`` (ros-industrial)     BSD-3-Clause     motor current
ur10       6     example-robot-data ``ur_description`` (ros-industrial)     BSD-3-Clause     motor current
=========  ====  ========================================================  ===============  =============

A :class:`RobotSpec` is a description, read from its URDF as XML (no dynamics library): the text the
models read (locked joints made fixed, mesh paths made absolute), the text the PyBullet plant loads (no
visual or collision shapes, joint limits, velocity limits and damping neutralized: PyBullet clamps joint
velocities at the URDF's ``velocity`` limit and adds limit constraints, neither of which the model
knows), its movable joints in chain order and their limits.  The models built from it live one layer
up (:func:`impactid.model.nominal_model`, :func:`impactid.model.geometry.robot_surfaces`).  Panda's two finger joints are locked (fixed at 0), so "link 7" is link 7 with the hand and
fingers.  For a URDF given by path, every movable joint must lie on one chain from the root to the end
link (``ee``, default: the chain's last link); movable joints off that chain are locked at 0.

A URDF given by path is checked as XML before any library reads it, each problem one line naming the file:
xacro (expand it first), duplicate links or joints, a joint whose parent or child link is not defined, a
link with two parents or links that are not one tree, origins, axes, limits, masses and inertias that are
not finite numbers (or an axis of zero length), unknown joint types, prismatic, floating and planar joints
(only revolute and continuous joints are modelled; a prismatic joint is never dropped silently).  Mesh
paths are resolved (relative to the URDF; ``package://pkg/...`` through ``ROS_PACKAGE_PATH``, the
example-robot-data share, or the standard layout ``pkg/urdf/robot.urdf``) and refused by name when they
lie outside the URDF's package or the package they name (``/etc/passwd``, ``../../../x``), are not mesh
files, or, for collision meshes, do not exist.
"""

from __future__ import annotations

import functools
import math
import os
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from impactid.robots.planar_arm import RobotParams, urdf_text

ROBOT_NAMES = ("planar3", "panda", "iiwa", "ur5", "ur10")
"""Robots known by name, in the order ``impactid robots`` lists them."""

SENSING = ("motor-current", "joint-torque")
"""How a robot measures joint torque: through motor currents (friction inside the measurement) or with
joint torque sensors on the link side (friction outside it)."""


class RobotError(ValueError):
    """A robot that cannot be loaded (one-line message)."""


def _erd_share() -> Path | None:
    """``share/`` of the example-robot-data package (installed by pip under ``cmeel.prefix``)."""
    for entry in sys.path:
        candidate = Path(entry) / "cmeel.prefix" / "share"
        if (candidate / "example-robot-data" / "robots").is_dir():
            return candidate
    return None


def _pybullet_data() -> Path:
    import pybullet_data  # a data-only package shipped with pybullet (does not import pybullet)

    return Path(pybullet_data.getDataPath())


@dataclass(frozen=True)
class RobotSpec:
    """A robot: where its URDF comes from and how impactid uses it.

    Parameters
    ----------
    name : str
        Registry name.
    description : str
        One line for ``impactid robots``.
    source : str
        Where the URDF comes from.
    licence : str
        The URDF's licence.
    sensing : str
        One of :data:`SENSING`.
    home : tuple of float
        A comfortable pose inside the joint limits, rad (scenarios start near it).
    urdf_file : str or None
        Path of the URDF (None for the generated planar arm).
    locked : tuple of str
        Movable joints to fix at 0.
    ee : str or None
        End link of the chain (URDFs given by path).
    surface_tolerance_m : float
        How far the real surface may lie from the collision meshes, m: a robot's cover, paint and its
        meshes' simplification (a simulator's convex hulls) -- the 3-D localization's surface tolerance unless
        one is given.
    """

    name: str
    description: str
    source: str
    licence: str
    sensing: str
    home: tuple[float, ...]
    urdf_file: str | None = None
    locked: tuple[str, ...] = ()
    ee: str | None = None
    surface_tolerance_m: float = 0.005

    @property
    def planar(self) -> bool:
        """Whether this is the paper's planar arm."""
        return self.name == "planar3"

    @property
    def n_joints(self) -> int:
        """Number of movable joints."""
        return len(self.home) if self.home else len(self.joint_names)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the movable joints from the base to the end of the chain (the models' order)."""
        return _movable_joints(self.urdf())[0]

    def home_pose(self) -> np.ndarray:
        """:attr:`home`, or for a URDF given by path the middle of each joint's range (0 where allowed)."""
        if self.home:
            return np.asarray(self.home, dtype=float)
        lower, upper = self.limits()
        return np.where((lower <= 0) & (upper >= 0), 0.0, 0.5 * (lower + upper))

    def urdf(self) -> str:
        """URDF text for the model: locked joints fixed, mesh paths absolute."""
        return _model_urdf(self)

    def plant_urdf(self) -> str:
        """URDF text for the PyBullet plant (see the module docstring)."""
        return plant_urdf(self.urdf())

    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint position limits (lower, upper), rad; the planar arm's are its scenarios' ranges."""
        if self.planar:
            return np.array([-np.pi, -np.pi, -np.pi]), np.array([np.pi, np.pi, np.pi])
        lower, upper = _movable_joints(self.urdf())[1:]
        return lower.copy(), upper.copy()

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``impactid robots --json`` and reports."""
        return {"name": self.name, "dof": self.n_joints, "description": self.description, "source": self.source,
                "licence": self.licence, "sensing": self.sensing, "home": self.home_pose().tolist(),
                "surface_tolerance_m": self.surface_tolerance_m}


def _registry() -> dict[str, RobotSpec]:
    erd = "example-robot-data/robots"
    return {
        "planar3": RobotSpec(
            name="planar3", description="the paper's 3-DoF planar arm (Table 2), vertical plane Oxz",
            source="generated by impactid from Table 2 (impactid.robots.planar_arm)", licence="MIT (impactid)",
            sensing="motor-current", home=(0.3, 1.2, 0.0)),
        "panda": RobotSpec(
            name="panda", description="Franka Emika Panda, fingers locked",
            source=f"example-robot-data {erd}/panda_description/urdf/panda.urdf (upstream franka_ros)",
            licence="Apache-2.0 (franka_description), packaged by example-robot-data (BSD-3-Clause)",
            sensing="joint-torque", home=(0.0, -0.6, 0.0, -2.2, 0.0, 1.7, 0.8),
            urdf_file=f"@erd/{erd}/panda_description/urdf/panda.urdf",
            locked=("panda_finger_joint1", "panda_finger_joint2")),
        "iiwa": RobotSpec(
            name="iiwa", description="KUKA LBR iiwa: pybullet_data's demo model (moving masses 4/4/3/2.7/1.7/1.8/0.3 kg, "
                                     "17.5 kg in all, round diagonal inertias: not a real iiwa 14's inertias, about 30 kg)",
            source="pybullet_data kuka_iiwa/model.urdf", licence="zlib (bullet3 / pybullet_data)",
            sensing="joint-torque", home=(0.0, 0.6, 0.0, -1.3, 0.0, 0.9, 0.0),
            urdf_file="@pybullet_data/kuka_iiwa/model.urdf",
            # its distal meshes are not convex: PyBullet's convex hulls (and so its contacts) lie 1-7 mm off them
            surface_tolerance_m=0.008),
        "ur5": RobotSpec(
            name="ur5", description="Universal Robots UR5",
            source=f"example-robot-data {erd}/ur_description/urdf/ur5_robot.urdf (upstream ros-industrial)",
            licence="BSD-3-Clause (ros-industrial universal_robot)",
            sensing="motor-current", home=(0.0, -1.4, 1.6, -1.8, -1.57, 0.0),
            urdf_file=f"@erd/{erd}/ur_description/urdf/ur5_robot.urdf"),
        "ur10": RobotSpec(
            name="ur10", description="Universal Robots UR10 (the robot of the real logs in shared/data)",
            source=f"example-robot-data {erd}/ur_description/urdf/ur10_robot.urdf (upstream ros-industrial)",
            licence="BSD-3-Clause (ros-industrial universal_robot)",
            sensing="motor-current", home=(0.0, -1.4, 1.6, -1.8, -1.57, 0.0),
            urdf_file=f"@erd/{erd}/ur_description/urdf/ur10_robot.urdf"),
    }


def available() -> tuple[RobotSpec, ...]:
    """Every robot known by name."""
    registry = _registry()
    return tuple(registry[n] for n in ROBOT_NAMES)


@functools.lru_cache(maxsize=16)
def get_robot(name: str, ee: str | None = None) -> RobotSpec:
    """A robot by registry name, or a URDF by path (``ee`` names the chain's end link).

    Raises
    ------
    RobotError
        Unknown name, missing file, or a URDF impactid cannot use.
    """
    registry = _registry()
    if name in registry:
        if ee is not None:
            raise RobotError(f"--ee applies to a URDF given by path, not to the named robot {name!r}")
        return registry[name]
    if name.lower().endswith((".xacro", ".urdf.xacro")):
        raise RobotError(f"{name}: is a xacro file; expand it to a URDF first (xacro {Path(name).name} > robot.urdf)")
    if not name.lower().endswith(".urdf"):
        raise RobotError(f"unknown robot {name!r}; known: {', '.join(ROBOT_NAMES)}, or a path to a .urdf file")
    path = Path(name)
    if not path.is_file():
        raise RobotError(f"{name}: no such URDF file")
    text = _read_urdf(path)
    root = _parse(text, name)
    validate_urdf(root, name)
    movable = [j for j in root.findall("joint") if j.get("type") in MOVABLE]
    if not movable:
        raise RobotError(f"{name}: the URDF has no movable joint")
    chain = _chain(root, ee, name)
    locked = tuple(j.get("name", "") for j in movable if j.get("name") not in chain)
    on_chain = [j for j in movable if j.get("name") in chain]
    if not on_chain:
        raise RobotError(f"{name}: no movable joint between the root link and --ee {ee!r} (the chain's end link must "
                         "lie beyond at least one revolute joint)")
    prismatic = [j.get("name") for j in on_chain if j.get("type") == "prismatic"]
    if prismatic:
        raise RobotError(f"{name}: joint {prismatic[0]!r} is prismatic; only revolute and continuous joints are "
                         "supported (fix it in the URDF, or end the chain before it with --ee)")
    spec = RobotSpec(
        name=str(path), description=f"URDF {path.name} ({len(on_chain)} joints)", source=str(path.resolve()),
        licence="the URDF's own", sensing="joint-torque", home=(), urdf_file=str(path.resolve()),
        locked=locked, ee=ee)
    _model_urdf(spec)  # resolve and check the mesh paths now, naming the file
    return spec


MOVABLE = ("revolute", "continuous", "prismatic")
JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
XACRO_NS = "http://www.ros.org/wiki/xacro"
MESH_SUFFIXES = (".stl", ".obj", ".dae", ".ply", ".off", ".glb", ".gltf")
"""What a mesh file may be (the formats trimesh reads)."""


def _numbers(text: str | None, count: int, default: str, what: str, where: str) -> list[float]:
    """``count`` finite numbers from an attribute's text (``default`` when absent), else RobotError."""
    parts = (default if text is None else text).split()
    try:
        values = [float(x) for x in parts]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise RobotError(f"{where}: {what} = {text!r} is not {count} finite number{'s' if count > 1 else ''}")
    return values


def validate_urdf(root: ET.Element, where: str) -> None:
    """Refuse, with one line naming ``where``, a URDF that impactid (or the parsers below it) cannot read
    as a fixed-base tree of revolute joints (see the module docstring)."""
    if not root.get("name"):
        raise RobotError(f"{where}: the <robot> element has no name")
    if any(el.tag.startswith(f"{{{XACRO_NS}}}") for el in root.iter()) or any(
            "${" in value or "$(" in value for el in root.iter() for value in el.attrib.values()):
        raise RobotError(f"{where}: is a xacro file (xacro elements or ${{...}} expressions); expand it to a URDF "
                         "first (xacro FILE > robot.urdf)")
    links = [link.get("name") for link in root.findall("link")]
    if any(not name for name in links):
        raise RobotError(f"{where}: a <link> has no name")
    seen: set[str] = set()
    for name in links:
        if name in seen:
            raise RobotError(f"{where}: link {name!r} is defined twice")
        seen.add(name)
    for link in root.findall("link"):
        _check_link(link, f"{where}: link {link.get('name')!r}")
    joint_names: set[str] = set()
    parent_of: dict[str, str] = {}
    for joint in root.findall("joint"):
        name = joint.get("name")
        if not name:
            raise RobotError(f"{where}: a <joint> has no name")
        if name in joint_names:
            raise RobotError(f"{where}: joint {name!r} is defined twice")
        joint_names.add(name)
        label = f"{where}: joint {name!r}"
        kind = joint.get("type")
        if kind is None:
            raise RobotError(f"{label} has no type")
        if kind not in JOINT_TYPES:
            raise RobotError(f"{label} has type {kind!r}, not one of {', '.join(JOINT_TYPES)}")
        if kind in ("floating", "planar"):
            raise RobotError(f"{label} is {kind}; impactid models fixed-base arms of revolute joints")
        ends = {}
        for tag in ("parent", "child"):
            element = joint.find(tag)
            link = element.get("link") if element is not None else None
            if not link:
                raise RobotError(f"{label} has no {tag} link")
            if link not in seen:
                raise RobotError(f"{label} names {tag} link {link!r}, which the URDF does not define")
            ends[tag] = link
        if ends["child"] in parent_of:
            raise RobotError(f"{where}: link {ends['child']!r} is the child of two joints ({parent_of[ends['child']]!r} "
                             f"and {name!r})")
        parent_of[ends["child"]] = name
        origin = joint.find("origin")
        if origin is not None:
            _numbers(origin.get("xyz"), 3, "0 0 0", "origin xyz", label)
            _numbers(origin.get("rpy"), 3, "0 0 0", "origin rpy", label)
        if kind in MOVABLE:
            axis = joint.find("axis")
            xyz = _numbers(axis.get("xyz") if axis is not None else None, 3, "1 0 0", "axis xyz", label)
            if math.sqrt(sum(v * v for v in xyz)) < 1e-9:
                raise RobotError(f"{label} has axis {' '.join(f'{v:g}' for v in xyz)}: a joint axis needs a direction")
        limit = joint.find("limit")
        if kind in ("revolute", "prismatic"):
            if limit is None:
                raise RobotError(f"{label} is {kind} without a <limit> (the URDF format requires one; a joint "
                                 "without limits is 'continuous')")
            for key in ("effort", "velocity"):
                if limit.get(key) is None:
                    raise RobotError(f"{label}: its <limit> has no {key} (the URDF format requires it)")
        if limit is not None:
            bounds = {}
            for key in ("lower", "upper", "effort", "velocity"):
                if limit.get(key) is not None:
                    bounds[key] = _numbers(limit.get(key), 1, "0", f"limit {key}", label)[0]
            if "lower" in bounds and "upper" in bounds and bounds["lower"] > bounds["upper"]:
                raise RobotError(f"{label}: limit lower {bounds['lower']:g} > upper {bounds['upper']:g}")
    roots = [name for name in links if name not in parent_of]
    if len(roots) != 1:
        raise RobotError(f"{where}: the links are not one tree ({len(roots)} root links"
                         + (f": {', '.join(repr(r) for r in roots[:3])}" if roots else ", a loop") + ")")


def _check_link(link: ET.Element, label: str) -> None:
    inertial = link.find("inertial")
    if inertial is not None:
        origin = inertial.find("origin")
        if origin is not None:
            _numbers(origin.get("xyz"), 3, "0 0 0", "inertial origin xyz", label)
            _numbers(origin.get("rpy"), 3, "0 0 0", "inertial origin rpy", label)
        mass = inertial.find("mass")
        if mass is None or mass.get("value") is None:
            raise RobotError(f"{label}: its <inertial> has no <mass value=...>")
        value = _numbers(mass.get("value"), 1, "nan", "mass", label)[0]
        if value < 0:
            raise RobotError(f"{label} has mass {value:g} kg; a mass cannot be negative")
        inertia = inertial.find("inertia")
        if inertia is None:
            raise RobotError(f"{label}: its <inertial> has no <inertia>")
        for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
            if inertia.get(key) is None:
                raise RobotError(f"{label}: its <inertia> has no {key}")
            _numbers(inertia.get(key), 1, "0", f"inertia {key}", label)
    for tag in ("collision", "visual"):
        for element in link.findall(tag):
            origin = element.find("origin")
            if origin is not None:
                _numbers(origin.get("xyz"), 3, "0 0 0", f"{tag} origin xyz", label)
                _numbers(origin.get("rpy"), 3, "0 0 0", f"{tag} origin rpy", label)
            geometry = element.find("geometry")
            if geometry is None:
                raise RobotError(f"{label}: a <{tag}> has no <geometry>")
            shapes = [child for child in geometry if child.tag in ("box", "cylinder", "sphere", "mesh")]
            if not shapes:
                raise RobotError(f"{label}: a <{tag}> geometry has no box, cylinder, sphere or mesh")
            for found in shapes:
                if found.tag == "mesh":
                    if not found.get("filename"):
                        raise RobotError(f"{label}: a <{tag}> mesh has no filename")
                    if found.get("scale") is not None:
                        _numbers(found.get("scale"), 3, "1 1 1", "mesh scale", label)
                    continue
                needed = {"box": {"size": 3}, "cylinder": {"radius": 1, "length": 1}, "sphere": {"radius": 1}}[found.tag]
                for key, count in needed.items():
                    if found.get(key) is None:
                        raise RobotError(f"{label}: a <{tag}> {found.tag} has no {key}")
                    if any(v < 0 for v in _numbers(found.get(key), count, "nan", f"{found.tag} {key}", label)):
                        raise RobotError(f"{label}: a <{tag}> {found.tag} {key} is negative")


def _read_urdf(path: Path) -> str:
    try:
        size = path.stat().st_size
        if size > 50_000_000:
            raise RobotError(f"{path}: {size} bytes is too large for a URDF")
        return path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise RobotError(f"{path}: cannot read the URDF ({exc})") from None


def _parse(text: str, where: str) -> ET.Element:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RobotError(f"{where}: not valid URDF XML ({exc})") from None
    if root.tag != "robot":
        raise RobotError(f"{where}: the root element is <{root.tag}>, not <robot>")
    return root


def _chain(root: ET.Element, ee: str | None, where: str) -> set[str]:
    """Names of the joints from the root link to ``ee`` (default: the end of the only movable chain)."""
    parent_of: dict[str, tuple[str, str]] = {}
    for j in root.findall("joint"):
        child, parent = j.find("child"), j.find("parent")
        if child is None or parent is None:
            raise RobotError(f"{where}: joint {j.get('name')!r} lacks a parent or child")
        parent_of[child.get("link", "")] = (parent.get("link", ""), j.get("name", ""))
    links = [link.get("name", "") for link in root.findall("link")]
    if ee is None:
        movable = {j.get("name") for j in root.findall("joint") if j.get("type") in MOVABLE}
        best: set[str] = set()
        for link in links:
            path = _path_to_root(link, parent_of)
            names = {name for name in path if name in movable}
            if len(names) > len(best):
                best = names
        branches = movable - best
        if branches:
            raise RobotError(f"{where}: the movable joints branch ({sorted(branches)[0]!r} is off the longest chain); "
                             "name the end link with --ee")
        return best
    if ee not in links:
        raise RobotError(f"{where}: no link named {ee!r} (--ee)")
    return set(_path_to_root(ee, parent_of))


def _path_to_root(link: str, parent_of: dict[str, tuple[str, str]]) -> list[str]:
    names, seen = [], set()
    while link in parent_of and link not in seen:
        seen.add(link)
        link, joint = parent_of[link]
        names.append(joint)
    return names


def _resolve(spec: RobotSpec) -> tuple[str, Path]:
    """The URDF text of ``spec`` and its file."""
    assert spec.urdf_file is not None
    location = spec.urdf_file
    if location.startswith("@erd/"):
        share = _erd_share()
        if share is None:
            raise RobotError(f"robot {spec.name!r} needs the example-robot-data package (pip install example-robot-data)")
        path = share / location[len("@erd/"):]
    elif location.startswith("@pybullet_data/"):
        path = _pybullet_data() / location[len("@pybullet_data/"):]
    else:
        path = Path(location)
    if not path.is_file():
        raise RobotError(f"robot {spec.name!r}: URDF {path} is missing")
    return _read_urdf(path), path


def package_root_of(urdf_path: Path) -> Path:
    """The package a URDF file belongs to: the nearest folder above it with a ``package.xml``, else the
    folder holding its ``urdf/`` folder (the standard layout ``pkg/urdf/robot.urdf``), else its own folder."""
    folder = urdf_path.parent
    for candidate in (folder, *list(folder.parents)[:3]):
        if (candidate / "package.xml").is_file():
            return candidate
    if folder.name in ("urdf", "robots") and folder.parent != folder:
        return folder.parent
    return folder


def _package_name(folder: Path) -> str | None:
    manifest = folder / "package.xml"
    if not manifest.is_file():
        return None
    try:
        name = ET.fromstring(manifest.read_text()).findtext("name")
    except (OSError, ET.ParseError, UnicodeDecodeError):
        return None
    return name.strip() if name else None


def find_package(name: str, urdf_path: Path) -> Path | None:
    """The folder of ROS package ``name``: the example-robot-data share, a ``ROS_PACKAGE_PATH`` entry (the
    package itself, or a folder holding it one or two levels down), or a folder above the URDF named so (or
    whose ``package.xml`` names it); None when none is found."""
    share = _erd_share()
    if name == "example-robot-data" and share is not None and (share / name).is_dir():
        return share / name
    for entry in filter(None, os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)):
        base = Path(entry).expanduser()
        if not base.is_dir():
            continue
        if base.name == name or _package_name(base) == name:
            return base
        for candidate in (base / name, *sorted(base.glob(f"*/{name}"))):
            if candidate.is_dir():
                return candidate
    for folder in (urdf_path.parent, *urdf_path.parent.parents):
        if folder.name == name or _package_name(folder) == name:
            return folder
    return None


def _mesh_file(filename: str, urdf_path: Path, collision: bool, where: str) -> str:
    """The absolute path of a mesh reference, checked (see the module docstring)."""
    own = package_root_of(urdf_path).resolve()
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        package, _, inner = rest.partition("/")
        root = find_package(package, urdf_path)
        if root is None and (urdf_path.parent / inner).exists():
            root = urdf_path.parent  # a flat layout: robot.urdf beside meshes/
        if root is None:
            if collision:
                raise RobotError(f"{where}: package {package!r} of mesh {filename!r} not found (set ROS_PACKAGE_PATH, "
                                 f"or keep the URDF in {package}/urdf/)")
            return filename  # a visual mesh nothing reads
        candidate, allowed = root / inner, root.resolve()
    else:
        local = filename[len("file://"):] if filename.startswith("file://") else filename
        candidate = Path(local) if os.path.isabs(local) else urdf_path.parent / local
        allowed = own
    resolved = Path(os.path.realpath(candidate))
    if not resolved.is_relative_to(allowed):
        raise RobotError(f"{where}: mesh {filename!r} lies outside the URDF's package ({allowed}); impactid reads "
                         "meshes from the robot's own package only")
    if resolved.suffix.lower() not in MESH_SUFFIXES:
        raise RobotError(f"{where}: mesh {filename!r} is not a mesh file ({', '.join(MESH_SUFFIXES)})")
    if collision and not resolved.is_file():
        raise RobotError(f"{where}: collision mesh {filename!r} does not exist ({resolved})")
    return str(candidate)


@functools.lru_cache(maxsize=16)
def _model_urdf(spec: RobotSpec) -> str:
    if spec.planar:
        return urdf_text(RobotParams())
    text, urdf_path = _resolve(spec)
    root = _parse(text, spec.name)
    for joint in root.findall("joint"):
        if joint.get("name") in spec.locked:
            joint.set("type", "fixed")
            for tag in ("axis", "limit", "dynamics", "mimic", "calibration", "safety_controller"):
                for child in joint.findall(tag):
                    joint.remove(child)
        elif joint.get("type") == "continuous":
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit", effort="1e6", velocity="1e6")
            limit.set("lower", str(-4 * np.pi))
            limit.set("upper", str(4 * np.pi))
    for link in root.findall("link"):
        for tag in ("collision", "visual"):
            for element in link.findall(tag):
                for mesh in element.iter("mesh"):
                    mesh.set("filename", _mesh_file(mesh.get("filename", ""), urdf_path, tag == "collision", spec.name))
    for tag in ("transmission", "gazebo"):
        for child in root.findall(tag):
            root.remove(child)
    return ET.tostring(root, encoding="unicode")


@functools.lru_cache(maxsize=16)
def plant_urdf(model_urdf: str) -> str:
    """The PyBullet plant's URDF text from a model URDF text (see the module docstring)."""
    root = ET.fromstring(model_urdf)
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for child in link.findall(tag):
                link.remove(child)
    for joint in root.findall("joint"):
        if joint.get("type") == "fixed":
            continue
        limit = joint.find("limit")
        if limit is None:
            limit = ET.SubElement(joint, "limit")
        limit.set("lower", "-1e9")
        limit.set("upper", "1e9")
        limit.set("effort", "1e9")
        limit.set("velocity", "1e9")
        dynamics = joint.find("dynamics")
        if dynamics is None:
            dynamics = ET.SubElement(joint, "dynamics")
        dynamics.set("damping", "0")
        dynamics.set("friction", "0")
    return ET.tostring(root, encoding="unicode")


@functools.lru_cache(maxsize=16)
def _movable_joints(model_urdf: str) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """Movable joints of a model URDF (locked ones already fixed) from the root outward, with their
    position limits (rad; a joint without a ``<limit>`` is unbounded)."""
    root = ET.fromstring(model_urdf)
    joints = root.findall("joint")
    parent_of = {}
    for j in joints:
        child, parent = j.find("child"), j.find("parent")
        if child is not None and parent is not None:
            parent_of[child.get("link", "")] = (parent.get("link", ""), j.get("name", ""))
    movable = [j for j in joints if j.get("type") in ("revolute", "continuous")]

    def depth(j: ET.Element) -> int:
        child = j.find("child")
        return len(_path_to_root(child.get("link", "") if child is not None else "", parent_of))

    movable.sort(key=depth)
    lower, upper = [], []
    for j in movable:
        limit = j.find("limit")
        lo = float(limit.get("lower", "-inf")) if limit is not None else -np.inf
        hi = float(limit.get("upper", "inf")) if limit is not None else np.inf
        lower.append(lo)
        upper.append(hi)
    return tuple(j.get("name", "") for j in movable), np.array(lower), np.array(upper)
