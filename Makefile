# nfsac-jax: every entry point a user types. `make help` lists them.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
PYTEST_ARGS ?=
# pytest-xdist workers for make test / test-fast: one per core (CI: 2); whole test files go to one
# worker (--dist loadfile), so a file's module fixtures (one MJX program per task) compile once;
# files go out in collection order, the costliest first (tests/conftest.py's COSTLIEST_FIRST).
TEST_WORKERS ?= 2
XDIST    := $(if $(filter-out 0 1,$(TEST_WORKERS)),-n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder,)

TASK     ?= hopper
PROTOCOL ?= gpu
RUNS     ?= runs
# JAX's persistent compilation cache for the training targets: a resumed or rerun preset loads its
# compiled programs instead of compiling them again (2026-12-14, 2-core CPU, a 4-segment toy run:
# 17.9 s wall cold, 8.1 s from the cache; docs/BENCHMARKS.md). `make bench-gpu` and the tests never use it (compile is measured).
XLA_CACHE ?= $(RUNS)/.xla-cache
TRAIN    := JAX_COMPILATION_CACHE_DIR=$(XLA_CACHE) JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=2 $(BIN)/nfsac train --quiet

.PHONY: help install test test-fast demo toy figures bench bench-flows bench-update bench-gpu clean \
        toy-grid mujoco mujoco-core brax-sac _preset sparse pybullet ablation shape table-mujoco table-sparse table-pybullet table-ablation table-shape tables table-gpu-archive curves

help:
	@echo "make install       create .venv and install nfsac-jax with [dev,bench,host,host-pybullet] (pinned, requirements.lock)"
	@echo "make test          install if needed, then run the test suite"
	@echo "make test-fast     the suite without the slow and MJX tests (a few minutes, while you work)"
	@echo "make demo          SAC-NF and SAC on four_goals, 5 vmapped seeds, trajectories figure"
	@echo "make toy           both toy experiments (four_goals, pitfall) and their figures"
	@echo "make toy-grid JOBS=1  the toy grid of docs/TOY.md (alpha x flow kind x flows, SAC), resumable, docs/toy_grid/*.csv"
	@echo "make figures       redraw every figure from the run folders under runs/"
	@echo "make bench         all CPU benchmarks (JSON on stdout)"
	@echo "make bench-flows   flows forward+log-det timings (JSON)"
	@echo "make bench-update  one SAC-NF update vs one Gaussian SAC update (JSON)"
	@echo "make mujoco   TASK=hopper PROTOCOL=gpu     SAC, SAC-NF and TD3 on one MuJoCo-table task (runs/mujoco/)"
	@echo "make brax-sac TASK=hopper BRAX_SEEDS=3  Brax's SAC trainer on the task, as a run folder (runs/mujoco/)"
	@echo "make mujoco-core JOBS=1 PROTOCOL=gpu  SAC and SAC-NF on hopper, walker2d, ant, halfcheetah, JOBS processes at once"
	@echo "make sparse   TASK=sparse_humanoid         SAC, SAC-NF and TD3 on a sparse task (runs/sparse/)"
	@echo "make pybullet TASK=pybullet_flagrun        Gaussian, radial, planar, IAF on a PyBullet analog (runs/pybullet/)"
	@echo "make ablation TASK=hopper                  SAC-NF conditional vs average base (runs/ablation/)"
	@echo "make shape   PROTOCOL=gpu                  nfsac analyse on SAC-NF and SAC of ant, walker2d, humanoid_rllab (runs/mujoco/)"
	@echo "make table-mujoco (table-sparse, table-pybullet, table-ablation, table-shape, tables)  tables from runs/"
	@echo "make table-gpu-archive  docs/RESULTS.md's GPU tables (mujoco, sparse, shape), curves and KL figures rebuilt from the CSVs archived in docs/gpu-*/ ($(ARCHIVE)/, default runs-archive/)"
	@echo "make curves        learning curves (mean over seeds, Savitzky-Golay window 7) of every task in runs/"
	@echo "make bench-gpu     nfsac bench gpu: ours vs Brax SAC and rejax SAC on MJX hopper (needs a GPU)"
	@echo "make clean         remove .venv and caches (runs/ is kept)"

$(STAMP): pyproject.toml requirements.lock
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q -c requirements.lock -e '.[dev,bench,host,host-pybullet]'
	touch $(STAMP)

install: $(STAMP)

# pytest exits 5 when it collected no test: treat that as a failure, never as green.
test: $(STAMP)
	@$(BIN)/python -m pytest -q $(XDIST) $(PYTEST_ARGS) tests; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests" >&2; exit 1; fi; exit $$rc

# Everything but the tests marked slow (a minute or more each) or mjx (MJX compiles): for use while working.
# Its compiled programs persist between runs in TEST_CACHE (JAX's cache, keyed by the program, the
# compile options and the jaxlib version), so a rerun compiles only what changed; `make test` (and
# CI) always starts from an empty one. TEST_CACHE=off: none; `make clean` empties it.
TEST_CACHE ?= .cache/xla-test-fast
TEST_CACHE_DIR := $(if $(filter off,$(TEST_CACHE)),,$(abspath $(TEST_CACHE)))
test-fast: $(STAMP)
	@$(if $(TEST_CACHE_DIR),mkdir -p $(TEST_CACHE_DIR) &&) NFSAC_TEST_XLA_CACHE=$(or $(TEST_CACHE_DIR),off) \
	$(BIN)/python -m pytest -q $(XDIST) -m "not slow and not mjx" $(PYTEST_ARGS) tests; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test-fast: pytest collected no tests" >&2; exit 1; fi; exit $$rc

# The README's main command: SAC-NF and SAC side by side (two processes, one per core); two
# environments per step (update-to-data ratio 1/2) keep it within a minute on a 2-core CPU.
demo: $(STAMP)
	@mkdir -p runs/demo
	@echo "training SAC-NF and SAC on four_goals, 5 vmapped seeds each ..."
	@$(BIN)/nfsac train --preset four_goals-sacnf --num-envs 2 --out runs/demo/sacnf --overwrite --quiet & p1=$$!; \
	 $(BIN)/nfsac train --preset four_goals-sac --num-envs 2 --out runs/demo/sac --overwrite --quiet & p2=$$!; \
	 wait $$p1 && wait $$p2
	@$(BIN)/nfsac figure four_goals runs/demo/sacnf runs/demo/sac --out runs/demo

toy: $(STAMP)
	@mkdir -p runs/toy
	@$(BIN)/nfsac train --preset four_goals-sacnf --out runs/toy/four_goals-sacnf --overwrite --quiet & p1=$$!; \
	 $(BIN)/nfsac train --preset four_goals-sac --out runs/toy/four_goals-sac --overwrite --quiet & p2=$$!; \
	 wait $$p1 && wait $$p2
	@$(BIN)/nfsac train --preset pitfall-sacnf --out runs/toy/pitfall-sacnf --overwrite --quiet & p1=$$!; \
	 $(BIN)/nfsac train --preset pitfall-sac --out runs/toy/pitfall-sac --overwrite --quiet & p2=$$!; \
	 wait $$p1 && wait $$p2
	@$(BIN)/nfsac figure four_goals runs/toy/four_goals-sacnf runs/toy/four_goals-sac --out runs/toy
	@$(BIN)/nfsac figure pitfall runs/toy/pitfall-sac runs/toy/pitfall-sacnf --out runs/toy
	@$(BIN)/nfsac figure curves runs/toy/pitfall-sac runs/toy/pitfall-sacnf --out runs/toy

# The toy grid of docs/TOY.md: one training program (5 vmapped seeds) per setting, JOBS at once, a CSV
# row per finished setting in docs/toy_grid/TASK.csv; a rerun skips the settings already there.
toy-grid: $(STAMP)
	$(BIN)/python docs/toy_grid.py --jobs $(JOBS) --runs $(RUNS)/toy_grid

# Every figure that the run folders under runs/ allow (grouped by folder and task).
figures: $(STAMP)
	$(BIN)/nfsac figure all runs

# One paper experiment per target; each agent is a preset f"{TASK}-{agent}-{PROTOCOL}" (experiments/).
# A finished run is resumed (and so skipped); an interrupted one continues from its checkpoint.
define run_preset
	@d=$(RUNS)/$(1)/$(2)-$(3)-$(PROTOCOL); \
	 if ls $$d/checkpoints 2>/dev/null | grep -qE '^[0-9]+$$'; then $(TRAIN) --preset $(2)-$(3)-$(PROTOCOL) --out $$d --resume; \
	 else $(TRAIN) --preset $(2)-$(3)-$(PROTOCOL) --out $$d --overwrite; fi
endef

mujoco: $(STAMP)
	$(call run_preset,mujoco,$(TASK),sac)
	$(call run_preset,mujoco,$(TASK),sacnf)
	$(call run_preset,mujoco,$(TASK),td3)

# The table's four core tasks x {SAC, SAC-NF}, JOBS processes sharing one GPU at once, each with
# 0.9/JOBS of the GPU memory (8 processes each growing their own pool ran out on an H100). The GPU
# time-slices between processes; whether JOBS > 1 beats one at a time is not measured yet (with 6-8
# processes at once, a 1,000-step evaluation of one process stretched to ~150 s).
CORE_TASKS ?= hopper walker2d ant halfcheetah
JOBS       ?= 1
mujoco-core: $(STAMP)
	@frac=$$(awk 'BEGIN{printf "%.3f", 0.9/$(JOBS)}'); \
	 for t in $(CORE_TASKS); do for a in sac sacnf; do echo "$$t $$a"; done; done | \
	 XLA_PYTHON_CLIENT_MEM_FRACTION=$$frac xargs -P $(JOBS) -L 1 sh -c \
	   '$(MAKE) --no-print-directory _preset GROUP=mujoco TASK=$$0 AGENT=$$1 PROTOCOL=$(PROTOCOL) TRAIN="$(TRAIN)"'

_preset:
	$(call run_preset,$(GROUP),$(TASK),$(AGENT))

# Brax's own SAC trainer on our MJX task at the protocol's settings, seeds one after another, written
# as our run folder (runs/mujoco/TASK-brax_sac-PROTOCOL), so `make table-mujoco` shows it as "Brax SAC".
BRAX_SEEDS ?= 3
brax-sac: $(STAMP)
	$(BIN)/nfsac brax-sac --task $(TASK) --protocol $(PROTOCOL) --seeds $(BRAX_SEEDS) \
	  --out $(RUNS)/mujoco/$(TASK)-brax_sac-$(PROTOCOL) --resume

sparse: $(STAMP)
	$(call run_preset,sparse,$(TASK),sac)
	$(call run_preset,sparse,$(TASK),sacnf)
	$(call run_preset,sparse,$(TASK),td3)

pybullet: $(STAMP)
	$(call run_preset,pybullet,$(TASK),gaussian)
	$(call run_preset,pybullet,$(TASK),radial)
	$(call run_preset,pybullet,$(TASK),planar)
	$(call run_preset,pybullet,$(TASK),iaf)

ablation: $(STAMP)
	$(call run_preset,ablation,ablation_$(TASK),conditional)
	$(call run_preset,ablation,ablation_$(TASK),average)

# The shape table's analyses: `nfsac analyse` on the SAC-NF run and its Gaussian SAC control of each of
# the paper's three shape tasks (from `make mujoco`); a run that is not there is named and skipped.
SHAPE_TASKS ?= ant walker2d humanoid_rllab
shape: $(STAMP)
	@for t in $(SHAPE_TASKS); do for a in sacnf sac; do d=$(RUNS)/mujoco/$$t-$$a-$(PROTOCOL); \
	  if [ -f $$d/policy.msgpack ]; then $(BIN)/nfsac analyse $$d || exit 1; \
	  else echo "shape: no trained run in $$d (make mujoco TASK=$$t PROTOCOL=$(PROTOCOL)); skipped"; fi; done; done

# (explicit targets: make skips pattern rules for .PHONY names)
table-mujoco table-sparse table-pybullet table-ablation table-shape: $(STAMP)
	$(BIN)/nfsac table $(@:table-%=%) $(RUNS) --protocol $(PROTOCOL) --out $(RUNS)

tables: table-mujoco table-sparse table-pybullet table-ablation table-shape

# The core GPU table of docs/RESULTS.md from the per-run CSVs archived under docs/gpu-*/ (docs/core_table.py
# names each cell's files); a fresh $(ARCHIVE)/ each time, outside runs/ so that `make table-mujoco`
# never mixes these rebuilt folders with your own runs.
ARCHIVE ?= runs-archive
table-gpu-archive: $(STAMP)
	rm -rf $(ARCHIVE)
	$(BIN)/python docs/core_table.py $(ARCHIVE)
	$(BIN)/nfsac figure all $(ARCHIVE)/table

curves: $(STAMP)
	$(BIN)/nfsac figure all $(RUNS)

# every row of issue 7's table: ours at 1/8/64 seeds, SAC-NF at 1/64, Brax's trainer, rejax at 1/64,
# both evaluation modes and both Adam layouts (1 seed), the parts at 1 and 64 seeds, the 64-seed
# SAC row at TF32 (`--precision highest,default`); an estimated ~25 min on an H100
BENCH_GPU_ARGS ?= --brax-steps 100000 --brax-evals 3 --eval-modes overlap,end --optimizer-layouts per_leaf,flat
bench-gpu: $(STAMP)
	$(BIN)/nfsac bench gpu --out $(RUNS)/bench $(BENCH_GPU_ARGS)

bench: bench-flows bench-update

bench-flows: $(STAMP)
	$(BIN)/nfsac bench flows

bench-update: $(STAMP)
	$(BIN)/nfsac bench update

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis build *.egg-info $(TEST_CACHE_DIR)
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
