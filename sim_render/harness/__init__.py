"""The harness: what wires the simulator (``sim_render``) to the library (``lfe_vision``).

The simulator core (the rest of ``sim_render``) renders and steps the scene and imports from
``lfe_vision`` only the shared vocabulary (features, actions, errors); the library never imports
``sim_render``. Everything that needs both lives here: the builder's trial runners, closed-loop
rollouts (exact features and vision in the loop), feature noise, disturbances, dataset writing
and recipes, recordings, the Q-learning and peer training environments, the scripted yardstick,
the evaluation protocol and its seeds, and the experiments ``lfe reproduce`` and ``lfe
robustness`` run, as importable functions. The ``lfe`` command (``tools/``) calls into it.

Public: the experiments as functions, imported from their modules (no names are re-exported
here, since several modules share their function's name):

- ``reproduce.reproduce`` (Table 1, Figure 5), ``robustness.robustness`` (disturbance sweeps),
  ``build.build`` (a state map), ``replay.replay`` and ``recording.record_episodes`` (closed
  loop with vision, Rerun recordings), ``qlearn.qlearn`` and ``peer_training.train_peer``
  (the baselines), ``dataset_writer.make_dataset`` (datasets from recipes), ``tune.tune``,
  ``demo.run_demo``, ``benchmarks.run_benchmark``;
- the pieces they are made of: ``episodes.run_episodes`` (rendered episodes in a worker pool),
  ``policy_eval.run_policy_fast`` (exact features), ``runners`` (the builder's trial runners),
  ``protocol`` (the evaluation seeds), ``execution`` (local or Ray backends).

The other modules are the wiring of these and may change.
"""

__all__: list[str] = []  # see above: the public functions live in their modules
