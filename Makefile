# rtff: `make run` runs one episode in simulation, `make test` runs the tests.
# Both create .venv and install the project on first use; .venv is reused afterwards.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.rtff-installed

.PHONY: run test test-all coverage bench lint format clean

# plugins/lerobot_policy_mact makes MACT a policy type of LeRobot's own scripts (lerobot-train);
# the cluster extra (ray) is installed so that the tests compare the Ray executor with the local one.
$(STAMP): pyproject.toml plugins/lerobot_policy_mact/pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev,cluster]" -e plugins/lerobot_policy_mact
	@touch $(STAMP)

# One episode (seed 0, default T-shirt panel, scripted expert, the learned estimator with the
# shipped perception/checkpoints/gat_default.safetensors, or the oracle without it); the summary ends with where
# the rerun recording is and the command that opens it.
run: $(STAMP)
	$(BIN)/rtff run

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -m "not slow" -q

test-all: $(STAMP)
	$(BIN)/python -m pytest -q

# The behaviour-tree tests with line and branch coverage of behaviors/, missing lines listed.
coverage: $(STAMP)
	$(BIN)/python -m pytest -m "not slow" -q tests/behaviors --cov=behaviors --cov-branch \
		--cov-report=term-missing

bench: $(STAMP)
	$(BIN)/python -m benchmarks

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
