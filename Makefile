# Two entry points (README): `make demo` and `make test`. Both build/refresh .venv themselves.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= out

# The compiled firmware for Python (cffi, API mode): the C controller step (both precisions) and the
# C DBC codec, rebuilt when their sources change. gcc comes from apt where the machine has none.
CEXT   := $(VENV)/.cext
CSRC   := $(wildcard firmware_model/csrc/*) firmware_model/c_law.py firmware_model/codegen.py \
          dbc/savgs.dbc dbc/csource.py dbc/ccodec.py
# `make firmware`: the flashed C (controller from the artifact, DBC codec, E2E CRC), library and CSV harness.
# FIRMWARE_DTYPE: float32 = the state space of a single-precision ECU (float64: what config/firmware.yaml runs).
ARTIFACT       ?= $(OUT)/controller.json
FIRMWARE_DIR   ?= $(OUT)/firmware
FIRMWARE_DTYPE ?= float32

.PHONY: demo test lint venv clean firmware secoc-key

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV) || \
	  { apt-get update -qq && apt-get install -y -qq python3-venv && $(PYTHON) -m venv $(VENV); }
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

$(CEXT): $(STAMP) $(CSRC)
	@command -v gcc >/dev/null || { apt-get update -qq && apt-get install -y -qq gcc libc6-dev; }
	$(BIN)/python -m firmware_model.c_law build
	$(BIN)/python -m dbc.ccodec build
	@touch $(CEXT)

# The full car's SecOC development key at config/network_full.yaml's secoc.key_file: made once, mode
# 0600, never committed (git would check it out world-readable, which the key loader refuses).
secoc-key: $(STAMP)
	@$(BIN)/savgs keygen --if-missing

venv: $(STAMP) $(CEXT) secoc-key

$(ARTIFACT): | $(STAMP)
	$(BIN)/savgs synth --out $(ARTIFACT) --no-plots

firmware: $(STAMP) $(ARTIFACT)
	@command -v gcc >/dev/null || { apt-get update -qq && apt-get install -y -qq gcc libc6-dev; }
	$(BIN)/python -m firmware_model.codegen --out $(FIRMWARE_DIR) --artifact $(ARTIFACT) --dtype $(FIRMWARE_DTYPE)
	$(BIN)/python -m dbc.csource --out $(FIRMWARE_DIR)
	$(BIN)/python -m firmware_model.cbuild $(FIRMWARE_DIR)

# Closed-loop bump run, passive vs SAVGS: table on stdout, plot and JSON in $(OUT)/.
demo: $(STAMP) $(CEXT) secoc-key
	$(BIN)/savgs demo --out $(OUT)

test: $(STAMP) $(CEXT) secoc-key
	@command -v systemd-analyze >/dev/null || { apt-get update -qq && apt-get install -y -qq systemd; }
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -m "not vcan"

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
	rm -f firmware_model/_savgs_fw_f*.so dbc/_savgs_codec*.so
