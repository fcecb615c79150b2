"""handpipe: tendon-driven anthropomorphic robot hands, from YAML to URDF, physics, pictures and CAN.

The Python API mirrors the MATLAB Robot Hand Toolbox (Finger, Hand, Solid,
translation, drive); the CLI (``handpipe``) runs the same code as batch stages.
Attributes are imported on first use so that ``import handpipe`` stays light.
"""

from __future__ import annotations

import importlib
import os
from typing import Any

# The one place the OpenGL backend is chosen: MuJoCo reads MUJOCO_GL when it is first
# imported, so it must be set before anything imports mujoco. OSMesa renders without a
# display (Debian libosmesa6); a user's own MUJOCO_GL (egl, glfw) is left alone.
os.environ.setdefault("MUJOCO_GL", "osmesa")

__version__ = "0.1.0"

_EXPORTS = {
    "Finger": "handpipe.api",
    "Hand": "handpipe.api",
    "Solid": "handpipe.model.geometry",
    "translation": "handpipe.model.kinematics",
    "rotation": "handpipe.model.kinematics",
    "load_hand": "handpipe.model.resolve",
    "build": "handpipe.compile.build",
    "HandSpec": "handpipe.model.resolve",
    "FingerSpec": "handpipe.model.resolve",
    "PinocchioHand": "handpipe.model.kinematics",
    "HandpipeError": "handpipe.errors",
    "ConfigError": "handpipe.errors",
    "BuildError": "handpipe.errors",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'handpipe' has no attribute {name!r}")
