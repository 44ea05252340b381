"""drake-mm: time-efficient pre-grasp approaching for a mobile UR5e, in Drake."""

__version__ = "0.1.0"
