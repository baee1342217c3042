"""The harness: what wires the simulator (``sim_render``) to the library (``lfe_vision``).

The simulator core (the rest of ``sim_render``) renders and steps the scene and imports from
``lfe_vision`` only the shared vocabulary (features, actions, errors); the library never imports
``sim_render``. Everything that needs both lives here: the builder's trial runners, closed-loop
rollouts (exact features and vision in the loop), feature noise, disturbances, dataset writing
and recipes, recordings, the Q-learning and peer training environments, the scripted yardstick,
the evaluation protocol and its seeds, and the experiments ``lfe reproduce`` and ``lfe
robustness`` run, as importable functions. The ``lfe`` command (``tools/``) calls into it.
"""
