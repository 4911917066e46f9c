"""Scene files: reading and parsing, keys and sweeps, case tables (``scene``), and running a scene
into ``Results`` (``run``)."""

from .run import Results, run_scene
from .scene import ACCURACY, INPUT_KEYS, Scene, load_scene, parse_scene, read_toml, resolved_scene

__all__ = [
    "ACCURACY",
    "INPUT_KEYS",
    "Results",
    "Scene",
    "load_scene",
    "parse_scene",
    "read_toml",
    "resolved_scene",
    "run_scene",
]
