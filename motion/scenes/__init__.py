"""Scene files (start, target, obstacles, events, optionally an arm) and their runs to a summary,
on a point or on the arm, with any registered method."""

from motion.errors import SceneError
from motion.scenes.methods import method_class
from motion.scenes.scene import RobotSpec, Scene, SceneObstacle, load_scene, parse_scene, save_scene
from motion.scenes.simulate import simulate
from motion.scenes.summary import SimulationResult

__all__ = [
    "RobotSpec",
    "Scene",
    "SceneError",
    "SceneObstacle",
    "SimulationResult",
    "load_scene",
    "method_class",
    "parse_scene",
    "save_scene",
    "simulate",
]
