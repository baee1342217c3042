"""Baselines the proposed state builder is compared with (the previous work's Q-learning).

- ``handmade``: the previous work's 319 hand-made states (9 ball x 27 goal sub-states + lost).
- ``qlearning``: SMDP Q-learning on them, batched, with an LEM schedule.
- ``qpolicy``: the saved ``lfe-q-table`` policy and its controller, registered here with
  ``lfe_vision.policies`` so that rendered episodes and ``lfe replay`` run it like a state map.
- ``peer_config`` and ``peers``: today's learners (Stable-Baselines3 PPO and DQN, ``lfe peers``):
  their settings and the saved ``lfe-sb3-policy`` network, registered here too (loading one
  needs the ``[peers]`` extra; importing this package does not).
"""

from lfe_vision.baselines import kdtree as kdtree  # registers the "lfe-kd-states" format
from lfe_vision.baselines import peers as peers
from lfe_vision.baselines.qpolicy import FORMAT, QController, QTablePolicy, controller_factory
from lfe_vision.policies import register_format

register_format(FORMAT, controller_factory)
register_format(peers.FORMAT, peers.controller_factory)

__all__ = ["FORMAT", "QController", "QTablePolicy"]
