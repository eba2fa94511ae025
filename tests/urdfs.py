"""URDF texts for tests: a plausible serial arm of any joint count that is no robot impactid knows."""

from __future__ import annotations


def chain_urdf(n: int = 6, mass: float = 3.0, name: str = "chain", joint: dict[int, str] | None = None,
               extra: str = "") -> str:
    """A serial arm of ``n`` revolute joints (axes alternating z and y, 0.3 m links, cylinders of radius 0.04 m
    as collision shapes); ``joint`` replaces joint k's attribute text (1-based, e.g. ``'type="prismatic"'``),
    ``extra`` is inserted before ``</robot>``."""
    joint = joint or {}
    parts, parent = [], "base"
    for k in range(1, n + 1):
        axis = "0 0 1" if k % 2 else "0 1 0"
        attrs = joint.get(k, f'type="revolute"')
        parts.append(f'''  <link name="l{k}">
    <inertial><origin xyz="0 0 0.15"/><mass value="{mass}"/>
      <inertia ixx="0.03" iyy="0.03" izz="0.005" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.04" length="0.3"/></geometry></collision>
  </link>
  <joint name="j{k}" {attrs}><parent link="{parent}"/><child link="l{k}"/>
    <origin xyz="0 0 {0.1 if k == 1 else 0.3}"/><axis xyz="{axis}"/>
    <limit lower="-3" upper="3" effort="300" velocity="3"/></joint>''')
        parent = f"l{k}"
    base = '''  <link name="base"><inertial><mass value="5"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/>
  </inertial></link>'''
    return f'<robot name="{name}">\n{base}\n' + "\n".join(parts) + f"\n{extra}</robot>\n"
