# Two commands do all the set-up on a fresh machine:
#   make train   # creates .venv on first use, then trains the default variant on the default scene
#   make test    # creates .venv on first use, then runs the test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# The CPU build of torch (a file on this project's machines; elsewhere pip fetches it).
TORCH  ?= torch==2.13.0
ARGS   ?=

.PHONY: train test lint bench clean

$(VENV)/.installed: pyproject.toml constraints.txt
	@# MuJoCo renders offscreen through EGL (Mesa): install it where it is missing and we may.
	@ldconfig -p | grep -q 'libEGL.so.1' || { [ "$$(id -u)" = 0 ] && apt-get update -qq && apt-get install -y -qq libegl1 libgl1-mesa-dri >/dev/null; } || echo "warning: no libEGL; videos will be off"
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q "$(TORCH)"
	$(BIN)/pip install -q -c constraints.txt -e ".[dev,ray]"
	touch $@

train: $(VENV)/.installed
	$(BIN)/python scripts/train.py $(ARGS)

test: $(VENV)/.installed
	$(BIN)/python -m pytest -q $(ARGS)

lint: $(VENV)/.installed
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

bench: $(VENV)/.installed
	$(BIN)/pip install -q -c constraints.txt -e ".[bench]"
	$(BIN)/python scripts/bench_env.py
	$(BIN)/python scripts/bench_buffer.py
	$(BIN)/python scripts/bench_train.py
	$(BIN)/python scripts/bench_lockstep.py

clean:
	rm -rf $(VENV) *.egg-info
