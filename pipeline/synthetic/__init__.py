"""Synthetic example tasks with exact ground truth, rendered with MuJoCo offscreen.

``build_example(name, size="small")`` gives a complete task workspace: scan
photos, a demo video of a hand-like occluder doing the task, and
``ground_truth/`` (meshes, poses, cameras, masks) for tests and benchmarks.
"""

from .build import EXAMPLES, SIZES, SizeSpec, build_example, code_version, default_root

__all__ = ["EXAMPLES", "SIZES", "SizeSpec", "build_example", "code_version", "default_root"]
