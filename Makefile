# `make demo` and `make test` create .venv with Python >= 3.12 if it is missing (lerobot 0.6 needs 3.12).
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# First a working python3.12 on PATH, else any Python 3.12 that pyenv has.
PYTHON312 ?= $(shell \
	if python3.12 -c 'import sys' >/dev/null 2>&1; then command -v python3.12; \
	elif command -v pyenv >/dev/null 2>&1; then \
		v=$$(pyenv versions --bare 2>/dev/null | grep -E '^3\.12(\.[0-9]+)?$$' | sort -V | tail -n 1); \
		[ -n "$$v" ] && PYENV_VERSION=$$v pyenv which python3.12 2>/dev/null; \
	fi)

.PHONY: demo test venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	@if [ ! -x $(PY) ]; then \
		[ -n "$(PYTHON312)" ] || { echo "error: Python 3.12 not found (tried python3.12 and pyenv)" >&2; exit 2; }; \
		$(PYTHON312) -m venv $(VENV); \
	fi
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/marmot benchmark --preset quick --out runs/quick

test: $(STAMP)
	$(PY) -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder

clean:
	rm -rf runs/ .pytest_cache
