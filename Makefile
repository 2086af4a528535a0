# Two commands on a fresh machine: `make demo` (the main job) and `make test`.
# Both set up their own environment first (deploy/setup.sh, idempotent).
PY := .venv/bin/python

.PHONY: setup demo test bench
setup:
	@bash deploy/setup.sh

demo: setup
	@$(PY) -m client.cli demo

# tests/compose in a process of its own, after the rest: it drives a Docker engine for minutes, and what
# it leaves in the test process must not reach the end-to-end systems (SCOTT_DT_COMPOSE_TEST=0: without it)
test: setup
	@$(PY) -m pytest --ignore=tests/compose
	@[ "$$SCOTT_DT_COMPOSE_TEST" = 0 ] || $(PY) -m pytest tests/compose

bench: setup
	@$(PY) -m benchmarks.planners
	@$(PY) -m benchmarks.render
	@$(PY) -m benchmarks.roundtrip
	@$(PY) -m benchmarks.robot
	@$(PY) -m benchmarks.scott_ceiling
	@$(PY) -m benchmarks.scott --skip-ceiling
	@$(PY) -m benchmarks.modelserver
	@$(PY) -m benchmarks.cold_start
	@$(PY) -m benchmarks.replicas
	@$(PY) -m benchmarks.faults
	@$(PY) -m benchmarks.load
