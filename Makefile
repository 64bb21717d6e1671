# vitrail: every set-up step a fresh machine needs lives here (CI runs .ci/run -> make test).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
PYTHON := $(BIN)/python
# Kept for the host-adapter fragments in mk/ (they expect VENV and PY).
STAMP := $(VENV)/.installed-stamp

.PHONY: all venv gl-deps demo test test-fast test-oldest bench bench-speed lint format clean \
	docs sdist-check

all: test

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

## make demo: install, then write the mosaic of the bundled sample photo and print where.
demo: venv
	$(BIN)/vitrail demo -o vitrail-demo.png

## make gl-deps: Mesa's headless EGL (llvmpipe), so the GL backend's tests run without a
## GPU; apt-get runs only for what is missing.  Without it those tests skip, saying why.
GL_DEBS := libegl1 libegl-mesa0 libgl1-mesa-dri
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
gl-deps:
	@missing=$$(for p in $(GL_DEBS); do \
		dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q 'ok installed' || echo $$p; \
	done); \
	if [ -n "$$missing" ]; then \
		echo "gl-deps: installing" $$missing; \
		{ $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get \
			install -y -qq --no-install-recommends $$missing; } >/dev/null 2>&1 \
		|| echo "gl-deps: could not install $$missing; the GL tests will be skipped"; \
	fi

## make test: install every test dependency, then run every test: the main suite, the
## engine on the oldest numpy/scipy, the GIMP filter in real GIMP 3 and the Blender
## extension in headless Blender (the last two fetch GIMP 3 and bpy once, then reuse them),
## the API reference (warnings are errors) and the sdist as a packager unpacks and tests it.
test: test-fast test-oldest test-gimp test-blender docs sdist-check

## make test-fast: the main suite only (engine, CLI, effects, animation, GL on llvmpipe).
test-fast: venv gl-deps
	$(BIN)/pytest

## make bench: the benchmark tables (see bench/README.md).  scikit-image gives the fidelity
## table its SSIM; it serves the bench only, so it is not a dependency of vitrail.
bench: venv bench-speed
	$(BIN)/pip install -q scikit-image
	$(PYTHON) bench/bench_engine.py
	$(PYTHON) bench/bench_threads.py
	$(PYTHON) bench/bench_fidelity.py
	$(PYTHON) bench/bench_effects.py
	$(PYTHON) bench/bench_gpu.py --quick
	$(PYTHON) bench/bench_reliability.py

## make bench-speed: vitrail mosaic against G'MIC's stained_glass as whole processes, and
## start-up (bench/out/speed.md).  G'MIC (PyPI gmic) is the reference only, so it lives in
## a venv of its own, bench/.venv-gmic, never in vitrail's.
GMIC_VENV := bench/.venv-gmic
$(GMIC_VENV)/.installed-stamp:
	$(PY) -m venv $(GMIC_VENV)
	$(GMIC_VENV)/bin/pip install -q gmic
	touch $@

bench-speed: venv $(GMIC_VENV)/.installed-stamp
	$(PYTHON) bench/bench_speed.py --gmic-python $(GMIC_VENV)/bin/python

## make docs: the API reference from the numpydoc docstrings (Sphinx autodoc + napoleon) in
## build/docs/; any warning fails the build.
DOCS_STAMP := $(VENV)/.docs-stamp
$(DOCS_STAMP): $(STAMP)
	$(BIN)/pip install -q -e '.[dev,docs]'
	touch $@

docs: $(DOCS_STAMP)
	$(BIN)/sphinx-build -W --keep-going -q -b html docs build/docs
	@echo "API reference: build/docs/index.html"

## make sdist-check: build the sdist and the wheel from it, check what they hold, unpack the
## sdist in a temporary folder, install it into a fresh venv and run its tests there
## (all must collect; packaging/check_sdist.py lists the fast subset that runs).
sdist-check: venv
	$(PYTHON) packaging/check_sdist.py

lint: venv
	$(BIN)/ruff check engine tests bench gimp_plugin blender_addon packaging docs/conf.py
	$(BIN)/ruff format --check engine tests bench gimp_plugin blender_addon packaging docs/conf.py

format: venv
	$(BIN)/ruff format engine tests bench gimp_plugin blender_addon packaging docs/conf.py
	$(BIN)/ruff check --fix engine tests bench gimp_plugin blender_addon packaging docs/conf.py

clean:
	rm -rf $(VENV) $(GMIC_VENV) build dist engine/*.egg-info .pytest_cache bench/out

-include mk/*.mk

## make test-oldest: the engine's tests on the oldest supported numpy and scipy (Blender
## pins numpy < 2), in a venv of their own.
OLDEST := .venv-oldest
$(OLDEST)/.installed-stamp: pyproject.toml
	$(PY) -m venv $(OLDEST)
	$(OLDEST)/bin/pip install -q "numpy==1.26.4" "scipy==1.11.4" pillow pypng pytest hypothesis \
		numba
	touch $@

## With numba (as pip installs vitrail), then the optimiser and the effects again without
## (as in GIMP's Python).
test-oldest: $(OLDEST)/.installed-stamp
	PYTHONPATH=engine $(OLDEST)/bin/python -m pytest -q -p no:cacheprovider \
		tests/test_schema.py tests/test_pixels.py tests/test_voronoi.py tests/test_lattice.py \
		tests/test_optimize.py tests/test_editing.py tests/test_progress.py tests/test_cli.py \
		tests/test_effects.py tests/test_diagram.py tests/test_svg.py tests/test_kernels.py \
		tests/test_relocate.py tests/test_paper_mode.py tests/test_process.py tests/test_contract.py
	VITRAIL_NUMBA=0 PYTHONPATH=engine $(OLDEST)/bin/python -m pytest -q -p no:cacheprovider \
		tests/test_voronoi.py tests/test_optimize.py tests/test_editing.py tests/test_kernels.py \
		tests/test_effects.py tests/test_relocate.py tests/test_paper_mode.py
