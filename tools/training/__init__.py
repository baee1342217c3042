"""Learning: the state builder's front end, Q-learning, the Stable-Baselines3 peers.

Importing it registers the Gymnasium environment with vision in the loop
(``lfe_vision/ShootPerceived-v0``), which this room owns.
"""

from gymnasium.envs.registration import register, registry

PERCEIVED_ENV_ID = "lfe_vision/ShootPerceived-v0"

if PERCEIVED_ENV_ID not in registry:
    register(id=PERCEIVED_ENV_ID, entry_point="lfe_tools.training.gym_perceived:ShootPerceivedEnv")
