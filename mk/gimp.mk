# GIMP 3 plug-in: build the bundle, install it, and test it in real GIMP 3.
# Included from the top Makefile (-include mk/*.mk), which defines VENV, PY (a Python to run
# stdlib-only scripts with) and STAMP (the venv's install stamp, when it has one).
#
#   make gimp-plugin    build/gimp/: the plug-in folder with the engine inside, its
#                       installers, a zip without wheels and one per platform with them
#   make install-gimp   install it into your GIMP 3 profiles (Linux), with its engine
#   make gimp-root      build, once, the Debian 13 root with GIMP 3.0 (needs root, ~3 min)
#   make gimp-root-3.2  build, once, a Debian forky root with GIMP 3.2 and NO numpy/scipy/numba
#                       in GIMP's Python (for the plug-in's vendored-wheels path; needs root)
#   make test-gimp      the GIMP tests in both roots (builds them when missing)
#   make bench-gimp     12 Mpx end to end in GIMP through each engine path, and the CLI
#
# The roots are cached outside the clone, in $(VITRAIL_CACHE)/gimp-root and
# $(VITRAIL_CACHE)/gimp32-root, and reused.

VITRAIL_CACHE ?= /var/cache/vitrail
VITRAIL_GIMP_ROOT ?= $(VITRAIL_CACHE)/gimp-root
VITRAIL_GIMP32_ROOT ?= $(VITRAIL_CACHE)/gimp32-root

.PHONY: gimp-plugin install-gimp gimp-root gimp-root-3.2 test-gimp bench-gimp gimp-screenshots

gimp-plugin:
	$(PY) packaging/gimp/build.py

# Builds the bundle with the wheels for this machine's python3 only, then installs it.
install-gimp:
	sh packaging/gimp/install.sh

gimp-root:
	VITRAIL_CACHE=$(VITRAIL_CACHE) VITRAIL_GIMP_ROOT=$(VITRAIL_GIMP_ROOT) sh tests/gimp/build-root.sh

# No python3-numpy/scipy/numba: the build fails if apt pulls any of them into GIMP's Python.
gimp-root-3.2:
	VITRAIL_CACHE=$(VITRAIL_CACHE) VITRAIL_GIMP_ROOT=$(VITRAIL_GIMP32_ROOT) \
	VITRAIL_GIMP_SUITE=forky VITRAIL_GIMP_PACKAGES="gimp python3-venv xvfb xauth xdotool" \
	VITRAIL_GIMP_NO_PY="numpy scipy numba" sh tests/gimp/build-root.sh

# pytest comes from the project's venv; $(STAMP) makes sure it is installed.
test-gimp: gimp-root gimp-root-3.2 $(STAMP)
	VITRAIL_GIMP_ROOT=$(VITRAIL_GIMP_ROOT) VITRAIL_GIMP32_ROOT=$(VITRAIL_GIMP32_ROOT) \
		$(VENV)/bin/python -m pytest tests/gimp

## make bench-gimp: the filter on a 12 Mpx photo in real GIMP 3.0 and 3.2, through each way
## its engine runs, against the command line in the same run (bench/out/gimp.md); and the
## dialog's live preview on it: latency after each change (bench/out/gimp-preview.md).
bench-gimp: gimp-root gimp-root-3.2 $(STAMP)
	VITRAIL_GIMP_ROOT=$(VITRAIL_GIMP_ROOT) VITRAIL_GIMP32_ROOT=$(VITRAIL_GIMP32_ROOT) \
		$(VENV)/bin/python bench/bench_gimp.py
	VITRAIL_GIMP_ROOT=$(VITRAIL_GIMP_ROOT) $(VENV)/bin/python bench/bench_gimp_preview.py

## make gimp-screenshots: the dialogs photographed by the GUI tests in real GIMP 3.0
## (docs/images/gimp-dialog.png, gimp-dialog-preview.png, used by the README).
gimp-screenshots: gimp-root $(STAMP)
	VITRAIL_GIMP_ROOT=$(VITRAIL_GIMP_ROOT) VITRAIL_SCREENSHOTS=$(CURDIR)/docs/images \
		$(VENV)/bin/python -m pytest -q tests/gimp/test_gimp.py -k gui
