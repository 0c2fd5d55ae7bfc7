# SISPO Studio: two commands do everything on a fresh Debian 12 machine.
#   make demo   set up, then run resources/examples/quick.sispo headless and write its report
#   make test   set up, then run the test suite (GUI tests under Xvfb)
# Both are idempotent: system packages and the .venv are installed only when missing or out of date.

PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEMO_OUT ?= build/demo
PYTEST_ARGS ?=

.PHONY: bench-reconstruct demo test test-slow sysdeps venv bench bench-dask dist install-user clean-demo lint-imports

sysdeps:
	@bash packaging/sysdeps.sh

$(STAMP): requirements.lock pyproject.toml
	@bash packaging/sysdeps.sh
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check --upgrade "pip==26.3"
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.lock
	$(PY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/sispo --batch resources/examples/quick.sispo --out $(DEMO_OUT) --cache build/cache

test: $(STAMP)
	xvfb-run -a -s "-screen 0 1600x1000x24" $(PY) -m pytest -q $(PYTEST_ARGS)

test-slow: $(STAMP)
	xvfb-run -a -s "-screen 0 1600x1000x24" $(PY) -m pytest -q -m slow $(PYTEST_ARGS)

bench: $(STAMP)
	$(PY) benchmarks/bench_foundation.py

# local executor against Dask LocalCluster with 1 and 2 workers (table + build/bench/dask.json)
bench-dask: $(STAMP)
	$(PY) benchmarks/bench_dask.py

bench-reconstruct: $(STAMP)
	$(PY) benchmarks/bench_reconstruct.py

# wheel + sdist in dist/ (the wheel is built from the sdist, so both are complete); docs/packaging.md
dist: $(STAMP)
	rm -rf dist
	$(PY) -m build --no-isolation --outdir dist .
	@ls -l dist

# a venv for this user in ~/.local/share/sispo-studio, `sispo` in ~/.local/bin, desktop entry + MIME type
install-user: dist
	bash packaging/install.sh --from dist/sispo_studio-$$($(PY) -c "import pipeline; print(pipeline.__version__)")-py3-none-any.whl

clean-demo:
	rm -rf $(DEMO_OUT)
