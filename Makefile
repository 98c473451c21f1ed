# Two set-up commands (README): `make demo` and `make test`.
# Both create .venv if missing and install the pinned dependencies and the project into it.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -c constraints.txt -e ".[test]" ruff
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/cuelab demo

# The tests that compare with stored data run a second time with numpy's SIMD dispatch limited
# to the x86-64 baseline, so that a golden file written on one CPU is checked as another reads it.
SIMD_LIMITED := NPY_DISABLE_CPU_FEATURES="X86_V3 X86_V4 AVX512_ICL AVX512_SPR"

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports --no-cache
	$(VENV)/bin/python -m pytest -q --durations=20
	if [ "$$(uname -m)" = x86_64 ]; then \
		$(SIMD_LIMITED) $(VENV)/bin/python -m pytest -q -m stored_data -p no:cacheprovider; \
	else echo "stored-data tests with limited SIMD: skipped (not an x86-64 machine)"; fi

bench: $(STAMP)
	$(VENV)/bin/python -m pip install --quiet -c constraints.txt -e ".[bench]"
	$(VENV)/bin/cuelab mca bench --mca mpc --json

clean:
	rm -rf $(VENV) build *.egg-info
