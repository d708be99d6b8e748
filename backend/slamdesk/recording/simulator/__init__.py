"""The survey simulator: synthetic rig recordings with ground truth (`slamdesk simulate`)."""

from .sim import compile_world, render_panorama, simulate, write_simulation
from .world import World, load_world

__all__ = ["World", "compile_world", "load_world", "render_panorama", "simulate", "write_simulation"]
