"""lfe_tools: what users run on top of the simulator (``sim_render``) and the library.

Everything that needs both lives here, in rooms by job, each importing only the rooms before it:

- ``running``: execution backends (local pool, Ray), clean shutdown, provenance;
- ``rollouts``: episodes with exact features or vision in the loop, the builder's trial runners,
  the evaluation protocol and its seeds, recordings and replays, the scripted yardstick;
- ``training``: building a state map, Q-learning, the Stable-Baselines3 peers;
- ``data``: datasets from recipes, their writers and exports;
- ``experiments``: Table 1, robustness sweeps, the memory study, perception tuning, the demo;
- ``benchmarks``: ``lfe bench`` and the cluster estimate;
- ``cli``: the ``lfe`` command.

The public API a newcomer needs is ``lfe_tools.api``.
"""
