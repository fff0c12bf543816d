<?xml version="1.0"?>
<robot name="two_link_seed">
<material name="frame"><color rgba="0.55 0.6 0.68 1"/></material><material name="motor"><color rgba="0.2 0.25 0.3 1"/></material><material name="handle"><color rgba="0.95 0.55 0.15 1"/></material>
<link name="world"/>
<joint name="J1" type="revolute"><parent link="world"/><child link="link1"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/><limit lower="-3.141592653589793" upper="3.141592653589793" effort="500" velocity="20"/></joint>
<link name="link1"><inertial><origin xyz="0.4 0 0" rpy="0 0 0"/><mass value="1"/><inertia ixx="1e-06" ixy="0" ixz="0" iyy="0.24" iyz="0" izz="0.24"/></inertial><visual><origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.04" length="1"/></geometry><material name="frame"/></visual><visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="motor"/></visual></link>
<joint name="J2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="1 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/><limit lower="-3.141592653589793" upper="3.141592653589793" effort="500" velocity="20"/></joint>
<link name="link2"><inertial><origin xyz="0.75 0 0" rpy="0 0 0"/><mass value="1.6"/><inertia ixx="1e-06" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.06"/></inertial><visual><origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/><geometry><cylinder radius="0.04" length="1"/></geometry><material name="frame"/></visual><visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="motor"/></visual></link>
<link name="handle"><visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry><material name="handle"/></visual></link>
<joint name="handle_frame" type="fixed"><parent link="link2"/><child link="handle"/><origin xyz="1 0 0" rpy="0 0 0"/></joint>
</robot>
