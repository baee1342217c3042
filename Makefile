# Two set-up commands: `make demo` and `make test`. Both create .venv when it is missing and
# install the project into it (editable, with the test extra) first. `make peers` and
# `make test-peers` add the [peers] extra (Stable-Baselines3 and a CPU build of torch);
# `make test-ray` the [ray] extra (the ray execution backend, docs/cluster.md); `make test-export`
# the [export] extra (lfe dataset export: pycocotools, pandas, Hugging Face datasets).
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PEERS_STAMP := $(VENV)/.installed-peers
RAY_STAMP := $(VENV)/.installed-ray
EXPORT_STAMP := $(VENV)/.installed-export
# Training steps of each peer in `make peers` (the comparison at a small scale, about a minute
# each; docs/peers.md has the full-scale command).
PEER_STEPS ?= 200000

.PHONY: demo table1-small table1-full test test-fast test-peers test-ray test-export test-soak test-chaos peers lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# The toolkit's jobs in about two minutes: a dataset made and verified, the committed maps
# driving with vision in the loop, a recording and a PNG strip, the committed headline figures.
demo: $(STAMP)
	$(BIN)/lfe demo --out out/demo

# Table 1 at the small scale: every method on the same held-out placements, vision in the loop
# (about ten minutes; cached in out/reproduce, so a re-run is quick; docs/results.md).
table1-small: $(STAMP)
	$(BIN)/lfe reproduce --out out/reproduce

# Table 1 at full scale (docs/results.md), every step of it: Q-learning over learner seeds 0-2,
# the peers at Q-learning's budget (the strongest by the last full run, RecurrentPPO, over seeds
# 0-2), then every row with vision in the loop. About 15 hours on 2 cores. Interrupt it and run
# it again: finished files are kept, a peer resumes from its checkpoint, lfe reproduce from its
# cache. PPO's and DQN's tunings chose their default settings (docs/peers.md), the runs trained
# here; their tuning records go beside them so that the table states the tuning and its cost.
FULL_STEPS := --steps 1500000 --eval-interval 125000
FULL_PEERS := ppo dqn ppo_memory dqn_memory ppo_stack recurrent_ppo recurrent_ppo_seed1 \
	recurrent_ppo_seed2
PEER_ARGS_ppo := ppo
PEER_ARGS_dqn := dqn
PEER_ARGS_ppo_memory := ppo --observation memory
PEER_ARGS_dqn_memory := dqn --observation memory
PEER_ARGS_ppo_stack := ppo --observation stack
PEER_ARGS_recurrent_ppo := recurrent-ppo
PEER_ARGS_recurrent_ppo_seed1 := recurrent-ppo --seed 1
PEER_ARGS_recurrent_ppo_seed2 := recurrent-ppo --seed 2

table1-full: out/q.json out/q_seed1.json out/q_seed2.json \
		$(FULL_PEERS:%=out/peers_full/%/policy.json)
	cp docs/results/tuning_ppo.json out/peers_full/ppo/tuning.json
	cp docs/results/tuning_dqn.json out/peers_full/dqn/tuning.json
	$(BIN)/lfe reproduce --full --q-table out/q.json --peers-from out/peers_full \
		--out out/reproduce_full

out/q.json: | $(STAMP)
	$(BIN)/lfe qlearn --out $@ $(FULL_STEPS)

out/q_seed%.json: | $(STAMP)
	$(BIN)/lfe qlearn --out $@ $(FULL_STEPS) --seed $*

out/peers_full/%/policy.json: | $(PEERS_STAMP)
	$(BIN)/lfe peers $(PEER_ARGS_$*) $(FULL_STEPS) --test-episodes 0 --out $(@D) \
		$$(test -d $(@D)/checkpoint && echo --resume)

# One pytest worker per core (pytest-xdist), each test file in one worker, so that a module's
# fixtures (a full default build, a tiny Table 1) are made once.
XDIST := -n auto --dist loadfile

test: $(STAMP)
	$(BIN)/python -m pytest -q $(XDIST) -m "not peers and not ray and not export and not chaos" --durations=15

# The edit loop (under 2 minutes): everything but the end-to-end tests marked slow.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q $(XDIST) -m "not peers and not ray and not export and not slow and not chaos"

$(PEERS_STAMP): pyproject.toml $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,peers]'
	touch $(PEERS_STAMP)

# Trains both peers, then Table 1 at the small scale with their rows beside the builder's.
peers: $(PEERS_STAMP)
	$(BIN)/lfe peers ppo --steps $(PEER_STEPS) --out out/peers/ppo
	$(BIN)/lfe peers dqn --steps $(PEER_STEPS) --out out/peers/dqn
	$(BIN)/lfe reproduce --out out/reproduce_peers --peers-from out/peers

test-peers: $(PEERS_STAMP)
	$(BIN)/python -m pytest -q -m peers

$(RAY_STAMP): pyproject.toml $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,ray]'
	touch $(RAY_STAMP)

# Ray traffic stays on loopback: as root, in a network namespace with only `lo` when possible.
test-ray: $(RAY_STAMP)
	@if [ "$$(id -u)" = 0 ] && unshare -n true 2>/dev/null; then \
	  echo "test-ray: in a network namespace with only loopback"; \
	  unshare -n sh -c 'ip link set lo up && $(BIN)/python -m pytest -q -m ray'; \
	else \
	  $(BIN)/python -m pytest -q -m ray; \
	fi

$(EXPORT_STAMP): pyproject.toml $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test,export]'
	touch $(EXPORT_STAMP)

# COCO and LeRobot exports read back with pycocotools and Hugging Face datasets (docs/datasets.md).
test-export: $(EXPORT_STAMP)
	$(BIN)/python -m pytest -q -m export

# Exit statuses under load (docs/reliability.md, "Exit status tells the truth"): every command
# that loads pyarrow, SOAK_RUNS fresh runs each (2 at a time) on the committed reference
# dataset beside two CPU-bound processes; any exit status but 0 fails. Counts in out/soak.json.
SOAK_RUNS ?= 100
test-soak: $(STAMP)
	$(BIN)/python tests/soak.py --runs $(SOAK_RUNS) --jobs 2 --record out/soak.json

# A tiny lfe reproduce SIGKILLed at 5 random moments and resumed after each must end with the
# uninterrupted run's table1.json (docs/reliability.md, "Chaos"; several minutes).
test-chaos: $(STAMP)
	$(BIN)/python -m pytest -q -m chaos

lint: $(STAMP)
	$(BIN)/ruff check lfe_vision sim_render tools tests

bench: $(STAMP)
	$(BIN)/lfe bench sim --json

clean:
	rm -rf out .pytest_cache
