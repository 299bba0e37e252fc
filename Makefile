# The README's two commands are `make demo` and `make test`; each sets up what it needs.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out/demo

.PHONY: venv demo demo-scan test lint bench clean

venv: $(STAMP)

# system-deps.sh checks the venv's interpreter, if there is one already, else $(PYTHON).
$(STAMP): pyproject.toml scripts/system-deps.sh
	PYTHON="$$(test -x $(BIN)/python && echo $(BIN)/python || echo $(PYTHON))" bash scripts/system-deps.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

demo: venv
	$(BIN)/mustaksheef mission --scene data/scenes/house.yaml --robots 3 --collab --fidelity full --out $(OUT)

demo-scan: venv
	$(BIN)/mustaksheef scan --scene data/scenes/house.yaml --route data/routes/house_loop.yaml --out out/scan

test: venv
	$(BIN)/python -m pytest -q

lint: venv
	$(BIN)/ruff check .

bench: venv
	$(BIN)/python benchmarks/bench_lidar.py
	$(BIN)/python benchmarks/bench_scan.py
	$(BIN)/python benchmarks/bench_allocation.py
	$(BIN)/python benchmarks/bench_merge.py
	$(BIN)/python benchmarks/bench_odometry.py
	$(BIN)/python benchmarks/bench_mission.py
	$(BIN)/python benchmarks/bench_clouds.py
	$(BIN)/python benchmarks/bench_cases.py
	$(BIN)/python benchmarks/bench_surface.py
	$(BIN)/python benchmarks/bench_ros.py
	$(BIN)/python benchmarks/bench_viewer.py

clean:
	rm -rf $(VENV) out
