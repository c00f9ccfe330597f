"""Robot model: the URDF (pinocchio) and the SEA parameters (config/sea_arm.yaml)."""

from umvic_ros.model.arm import ArmModel
from umvic_ros.model.sea import DescriptionError, SeaParameters

__all__ = ["ArmModel", "DescriptionError", "SeaParameters"]
