"""The evaluation protocol's seeds: which placements measure, which ones develop.

Every measurement of a finished policy (``lfe replay``, ``lfe reproduce``, ``lfe robustness``,
the peers' held-out test) uses ``HELD_OUT_SEED``; designs are compared on
``DEVELOPMENT_SEEDS``; learning curves (Q-learning, the peers) validate on ``VALIDATION_SEED``;
every method's snapshots are measured, for the learning-curve plot only, on ``REPORT_SEED``.
"""

from __future__ import annotations

#: Seed of the held-out evaluation placements (``visible`` and ``anywhere``): used only for
#: final measurements, never to choose a design. Chosen fresh when the learned method stopped
#: using a hand-written rule; no builder, rule or setting was compared on it.
HELD_OUT_SEED = 20_261_215
#: Development placement seeds, where designs are compared. The first is the former held-out
#: seed (the ``line_up`` rule was chosen on it, so it no longer measures anything unseen).
DEVELOPMENT_SEEDS = (20_240_601, 1, 2)
#: Seed of the held-out frames of every appearance preset (perception per condition, the
#: tuned config's score): no threshold was chosen on them, and ``lfe tune`` refuses it.
PRESET_SEED = 12345
#: Seed of the fixed validation placements of the learning curves (Q-learning and the peers).
VALIDATION_SEED = 777
#: Held-out placements per kind in the full-scale measurements (Table 1, the Q-learning and
#: the peers' tests): the one default of every ``test_episodes``.
HELD_OUT_EPISODES = 300
#: Validation placements of the Q-learning curve (the peers' ``PeerConfig.eval_episodes``, in
#: the library, is the same number).
VALIDATION_EPISODES = 100
#: Seed of the report set (``lfe_tools.experiments.report_set``): the placements on which every
#: method's snapshots (builder levels, validation points) are measured for the learning-curve
#: plot and the steps-to-reach table. No method sees these results; distinct from every seed
#: above and from the builders' coverage starts (builder seed + 99,991 and + 99,992).
REPORT_SEED = 31_415
#: Report-set placements per kind (``visible`` and ``anywhere``).
REPORT_EPISODES = 100
