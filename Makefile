# Two commands for a fresh machine: `make demo` and `make test` (both bootstrap .venv on first use).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
EXTRAS ?= env,torch,test

.PHONY: demo test test-slow test-all test-docker perf bootstrap clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@$(PY) -m pip install --quiet --upgrade pip
	@$(PY) -m pip install --quiet -e ".[$(EXTRAS)]"
	@touch $(STAMP)

bootstrap: $(STAMP)

demo: $(STAMP)
	@$(PY) -m tma demo

test: $(STAMP)
	@$(PY) -m pytest -q

# The long end-to-end tests (security recipes, faults, launcher and compose runs); CI runs them too.
test-slow: $(STAMP)
	@$(PY) -m pytest -q -m slow

# Everything, the 10,000-case fuzz soak included.
test-all: $(STAMP)
	@$(PY) -m pytest -q -m ""

# The compose benchmark on a real Docker engine (installs docker.io, starts a private dockerd, builds
# the images; skips in one line where no engine can run). Not part of `make test`: it takes minutes.
test-docker: $(STAMP)
	@$(PY) docker/smoke.py

perf: $(STAMP)
	@$(PY) -m perf.teacher_rtt
	@$(PY) -m perf.teacher_throughput --clients 8

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
