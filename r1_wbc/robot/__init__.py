"""The robot: its model (URDF → Pinocchio, groups, frames), its typed configuration and the driver's error codes."""
