"""Import MuJoCo with a working off-screen OpenGL backend.

MuJoCo picks its GL backend from ``MUJOCO_GL`` when it is imported. On a headless machine (no
``DISPLAY``) and with ``MUJOCO_GL`` unset we choose EGL, which Mesa's software renderer provides.
This is the project's only write to the environment, and its documented default: every module
of ``sim_render`` imports ``mujoco`` from here, so the choice is made before the first import,
and worker processes inherit it. (MuJoCo's EGL backend sets ``PYOPENGL_PLATFORM`` itself.)
"""

from __future__ import annotations

import os

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

import mujoco  # noqa: E402
from mujoco import rollout  # noqa: E402  (after the backend choice, as mujoco itself)

from lfe_vision.errors import RenderError  # noqa: E402

EGL_HINT = (
    "off-screen rendering needs EGL: install the Debian packages libegl1 libegl-mesa0 "
    "libgl1-mesa-dri (apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri), "
    "or set MUJOCO_GL to a backend that works here"
)


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """Create a ``mujoco.Renderer``, turning a missing GL backend into a clear RenderError."""
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # mujoco raises plain Exceptions from the GL layer
        backend = os.environ.get("MUJOCO_GL", "<unset>")
        raise RenderError(
            f"could not create an OpenGL context (MUJOCO_GL={backend}): {exc}; {EGL_HINT}"
        ) from exc


__all__ = ["EGL_HINT", "make_renderer", "mujoco", "rollout"]
