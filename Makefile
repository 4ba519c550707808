# Set-up and the two everyday commands. `make run` and `make test` create .venv on first use.
VENV ?= .venv
PY := $(VENV)/bin/python
# The torch/torchvision pair these machines carry as wheels (cvvdp needs torchvision beside torch).
TORCH_PINS := torch==2.14.1 torchvision==0.29.1
STAMP := $(VENV)/.installed

.PHONY: run test test-fast lint clean

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q $(TORCH_PINS)
	$(PY) -m pip install -q -e '.[test,validate,export]'
	touch $(STAMP)

# The main job on built-in synthetic data.
run: $(STAMP)
	mkdir -p out
	$(VENV)/bin/envstrata sequence --out out/flame -n 300 --width 64 --height 64 --gt-resolution 64x32

test: $(STAMP)
	$(PY) -m pytest -q

# A few minutes for newcomers: the unit tests and a subset of the stress corpus (parsing and the
# public API), without the end-to-end runs (tests/experiments), the rest of the stress corpus,
# the command-line subprocess tests (tests/cli) and the tests marked slow; stops at the first failure.
FAST_STRESS := tests/stress/test_parsing.py tests/stress/test_public_api.py
test-fast: $(STAMP)
	$(PY) -m pytest -q -x -m "not slow" --ignore=tests/experiments --ignore=tests/stress --ignore=tests/cli
	$(PY) -m pytest -q -x -m "not slow" $(FAST_STRESS)

# Lint and formatting (ruff, configured in pyproject.toml); CI runs it before the tests.
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf $(VENV) out .pytest_cache
