"""Baselines the proposed state builder is compared with (the previous work's Q-learning).

- ``handmade``: the previous work's 319 hand-made states (9 ball x 27 goal sub-states + lost).
- ``qlearning``: SMDP Q-learning on them, batched, with an LEM schedule.
- ``qpolicy``: the saved ``lfe-q-table`` policy and its controller, registered here with
  ``lfe_vision.policies`` so that rendered episodes and ``lfe replay`` run it like a state map.
- ``peer_config`` and ``peers``: today's learners (Stable-Baselines3 PPO and DQN, ``lfe peers``):
  their settings and the saved ``lfe-sb3-policy`` network, registered here too (loading one
  needs the ``[peers]`` extra; importing this package does not).
- ``kdtree``: the kd-tree partition of the builder's vectors (``lfe-kd-states``).
- ``reference``: ``AlwaysForward``, the reference that needs no learning (FF every period).

Public: what ``__all__`` lists (the saved Q-table policy, its controller and format name,
``AlwaysForward``, and the ``kdtree`` and ``peers`` modules); the other modules are imported by name
(``from lfe_vision.baselines.handmade import classify``). Their saved formats are listed in
``lfe_vision.policies.FORMATS`` (loaded on first use), so importing this package registers
nothing.
"""

from lfe_vision.baselines import kdtree as kdtree
from lfe_vision.baselines import peers as peers
from lfe_vision.baselines.qpolicy import FORMAT, QController, QTablePolicy
from lfe_vision.baselines.reference import AlwaysForward

__all__ = ["FORMAT", "AlwaysForward", "QController", "QTablePolicy", "kdtree", "peers"]
