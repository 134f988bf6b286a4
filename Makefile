# humous_lite: one command to set up and run everything, one to test.
#   make            create .venv, install, build the dataset, execute every notebook into build/notebooks/
#   make test       the full test suite (unit, conformance, notebooks, browser)
#   make lab        open JupyterLab on notebooks/
#   make reproduce  the paper's Tables 1 and 2 into results/full/ (PROFILE=smoke|full|paper)
#   make verify-full  rerun the full-profile checks that the shipped checkpoints decide (after retraining one)
#   make wheelhouse every pinned requirement as wheels into build/wheelhouse/, for a room without network
#   make install WHEELHOUSE=DIR   install from such a folder, with no network (pip --no-index)
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
PROFILE ?= full
STAMP  := $(VENV)/.installed
WHEELHOUSE ?=
PIP_FROM := $(if $(WHEELHOUSE),--no-index --find-links $(WHEELHOUSE))

.PHONY: all install notebooks test lab data stub bench browser-deps clean reproduce verify-full wheelhouse

all: notebooks

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet $(PIP_FROM) --upgrade pip
	# CI's install path: exactly this CPU build (any other version or range pulls a multi-GB CUDA build)
	$(BIN)/pip install --quiet $(PIP_FROM) torch==2.13.0
	$(BIN)/pip install --quiet $(PIP_FROM) -e '.[notebooks,test,scene]'
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 >/dev/null
	touch $(STAMP)

install: $(STAMP)

# the full profile's notebooks read the 2,000-motion dataset: built first, with its progress bar (the smoke one uses the stub)
notebooks: $(STAMP) $(if $(filter full,$(PROFILE)),data)
	$(BIN)/humous notebooks --profile $(PROFILE) --out build/notebooks $(if $(ONLY),--only $(ONLY))

# notebooks 02, 03, 04, 05 and appendix A in the full profile; records what passed in notebooks/params/full_verified.json,
# which tests/test_full_profile_guard.py compares with the shipped checkpoints
verify-full: $(STAMP)
	$(BIN)/humous verify-full

# Debian's Chromium for the browser test (playwright's own browser download cannot work offline)
browser-deps:
	@if [ ! -x /usr/bin/chromium ]; then \
	  if [ "$$(id -u)" = "0" ]; then apt-get update -qq && apt-get install -y -qq chromium >/dev/null; \
	  else echo "note: /usr/bin/chromium missing and not root: the browser test will be skipped"; fi; fi

test: $(STAMP) browser-deps
	TQDM_DISABLE=1 MPLBACKEND=Agg $(BIN)/python -m pytest -q -ra --durations=25

# the paper's Tables 1 and 2 into results/$(PROFILE)/ (full: about 4 hours on 2 cores, see docs/experiments.md; resumable)
reproduce: $(STAMP)
	$(BIN)/humous reproduce --profile $(PROFILE)

lab: $(STAMP)
	$(BIN)/jupyter lab notebooks/

# the 2,000-motion dataset the notebooks and recipes use ("synthetic:2000:1"), built once into data/
# (otherwise the first notebook that needs it builds it, inside a timed cell: `humous doctor` says which)
data: $(STAMP)
	$(BIN)/python -c "from humous_lite.data.spec import resolve_data; print(resolve_data('synthetic:2000:1'))"

wheelhouse: $(STAMP)
	$(BIN)/humous wheelhouse build/wheelhouse

stub: $(STAMP)
	$(BIN)/humous stub

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_data.py
	$(BIN)/python benchmarks/bench_mdm.py
	$(BIN)/python benchmarks/bench_t2m_quality.py
	$(BIN)/python benchmarks/bench_prompts.py
	$(BIN)/python benchmarks/bench_noise_leak.py
	$(BIN)/python benchmarks/bench_control.py
	$(BIN)/python benchmarks/bench_branch_chain.py
	$(BIN)/python benchmarks/bench_refine.py --mode quality
	$(BIN)/python benchmarks/bench_refine.py --mode speed
	$(BIN)/python benchmarks/bench_scene.py

clean:
	rm -rf build .pytest_cache
