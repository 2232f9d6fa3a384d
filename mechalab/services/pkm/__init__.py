"""The Robotenis parallel robot rig service."""
