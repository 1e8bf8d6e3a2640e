# SeMoCo: `make demo` runs the whole pipeline on the embedded default corpus; `make test` runs the tests.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
KERNEL := $(VENV)/.kernel
DEMO_DIR ?= runs/demo

.PHONY: install demo results test test-fast lint format bench clean

install: $(STAMP) $(KERNEL)

# One pip command resolves torch==2.13.0 (CPU build on disk) together with everything that
# depends on it; the three packages install editable on top without re-resolving torch.
$(STAMP): requirements-dev.txt shared-motion/pyproject.toml tokenizer/pyproject.toml generator/pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -r requirements-dev.txt
	$(BIN)/pip install -q --no-deps -e shared-motion -e tokenizer -e generator
	touch $(STAMP)

# The generator's CPU sampling kernel, compiled once into torch's extension cache (about 30 s;
# where it cannot be built, a warning: fp32 sampling falls back to torch's layers).
$(KERNEL): $(STAMP) generator/src/semoco_generator/infer/kernels/gemv.cpp
	$(BIN)/python -c "from semoco_generator.infer.kernels import available; available()"
	touch $(KERNEL)

demo: $(STAMP) $(KERNEL)
	DEMO_DIR=$(DEMO_DIR) PATH=$(abspath $(BIN)):$$PATH bash scripts/demo.sh
	$(MAKE) results DEMO_DIR=$(DEMO_DIR)

# The README's results block and docs/results.md, from the demo's reports (scripts/results.py;
# standard library only). Commit docs/results/*.json with the rendered docs.
results:
	python3 scripts/results.py extract $(DEMO_DIR)/reports --out docs/results
	python3 scripts/results.py render

test: $(STAMP) $(KERNEL)
	HF_HUB_OFFLINE=1 PATH=$(abspath $(BIN)):$$PATH $(BIN)/pytest -q

test-fast: $(STAMP) $(KERNEL)
	HF_HUB_OFFLINE=1 PATH=$(abspath $(BIN)):$$PATH $(BIN)/pytest -q -m "not slow"

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

bench: $(STAMP) $(KERNEL)
	HF_HUB_OFFLINE=1 PATH=$(abspath $(BIN)):$$PATH $(BIN)/python -m benchmarks

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
