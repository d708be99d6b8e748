"""The survey simulator: synthetic rig recordings with ground truth (`slamdesk simulate`)."""

from .sim import compile_world, render_panorama, simulate, write_simulation
from .builtin import load_world
from .generator import generate_world
from .world import World

__all__ = ["World", "compile_world", "generate_world", "load_world", "render_panorama", "simulate", "write_simulation"]
