"""Gymnasium registration of the soccer task (imported by ``sim_render``; imports no MuJoCo).

- ``lfe_vision/Shoot-v0``: ``sim_render.gym_env.ShootEnv``, exact feature observations;
- ``lfe_vision/ShootPixels-v0``: the same with ``obs="pixels"`` (the onboard frame);
- ``lfe_vision/ShootMemory-v0``: the same with ``obs="memory"`` (the features and the memory of
  what left the view, ``lfe_vision.memory``), with the same native vector entry point;

``lfe_vision/ShootPerceived-v0`` (features measured by the perception pipeline on rendered
frames) needs the library's perception as well, so it is registered by ``lfe_tools.training``.

``Shoot-v0`` and ``ShootMemory-v0`` also have a native vector entry point
(``sim_render.gym_vector.ShootVectorEnv``):
``gymnasium.make_vec("lfe_vision/Shoot-v0", num_envs=16, vectorization_mode="vector_entry_point")``.
Episodes end by themselves at the scene's ``max_steps`` (truncation), so no ``TimeLimit``
wrapper is added.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

ENV_IDS = (
    "lfe_vision/Shoot-v0",
    "lfe_vision/ShootPixels-v0",
    "lfe_vision/ShootMemory-v0",
)


def register_envs() -> None:
    """Register the ids of ``ENV_IDS`` (once; a second call changes nothing)."""
    specs = {
        "lfe_vision/Shoot-v0": {
            "entry_point": "sim_render.gym_env:ShootEnv",
            "vector_entry_point": "sim_render.gym_vector:ShootVectorEnv",
            "kwargs": {"obs": "features"},
        },
        "lfe_vision/ShootPixels-v0": {
            "entry_point": "sim_render.gym_env:ShootEnv",
            "kwargs": {"obs": "pixels"},
        },
        "lfe_vision/ShootMemory-v0": {
            "entry_point": "sim_render.gym_env:ShootEnv",
            "vector_entry_point": "sim_render.gym_vector:ShootVectorEnv",
            "kwargs": {"obs": "memory"},
        },
    }
    for env_id, spec in specs.items():
        if env_id not in registry:
            register(id=env_id, **spec)


register_envs()
