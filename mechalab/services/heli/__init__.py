"""The 3-DOF helicopter rig service."""
