# The two front-door commands (see README.md): `make demo` and `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: install demo test bench clean

$(BIN)/swarm: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(BIN)/swarm

install: $(BIN)/swarm

demo: install
	$(BIN)/swarm demo --out runs/demo

# The live view's browser test drives Debian's chromium (playwright is in the test extra; it
# never downloads a browser of its own). CI runs as root on a fresh Debian machine: install it.
CHROMIUM ?= /usr/bin/chromium

$(CHROMIUM):
	@echo "make test: installing Debian's chromium for the browser test (about a minute)"
	@if [ "$$(id -u)" != 0 ]; then echo "make test: $(CHROMIUM) is missing: run 'sudo apt-get install -y chromium' (or make test as root)"; exit 1; fi
	DEBIAN_FRONTEND=noninteractive apt-get update -q
	DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium

test: install $(CHROMIUM)
	$(BIN)/python -m pytest -q

bench: install
	$(BIN)/python -m bench

clean:
	rm -rf $(VENV) runs build *.egg-info
