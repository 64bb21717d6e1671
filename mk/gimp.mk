# GIMP 3 plug-in: build the bundle, install it, and test it in real GIMP 3.
# Included from the top Makefile (-include mk/*.mk), which defines VENV, PY (a Python to run
# stdlib-only scripts with) and STAMP (the venv's install stamp, when it has one).
#
#   make gimp-plugin    build/gimp/: the plug-in folder with the engine inside, and a zip
#   make install-gimp   install it into your GIMP 3 profile (Linux)
#   make gimp-root      build, once, the Debian 13 root with GIMP 3.0 (needs root, ~3 min)
#   make test-gimp      the GIMP tests in that root (builds it when missing)
#
# The root is cached outside the clone, in $(VITRAIL_CACHE)/gimp-root, and reused.

VITRAIL_CACHE ?= /var/cache/vitrail
VITRAIL_GIMP_ROOT ?= $(VITRAIL_CACHE)/gimp-root

.PHONY: gimp-plugin install-gimp gimp-root test-gimp

gimp-plugin:
	$(PY) packaging/gimp/build.py

install-gimp: gimp-plugin
	sh build/gimp/install.sh

gimp-root:
	VITRAIL_CACHE=$(VITRAIL_CACHE) VITRAIL_GIMP_ROOT=$(VITRAIL_GIMP_ROOT) sh tests/gimp/build-root.sh

# pytest comes from the project's venv; $(STAMP) makes sure it is installed.
test-gimp: gimp-root $(STAMP)
	VITRAIL_GIMP_ROOT=$(VITRAIL_GIMP_ROOT) $(VENV)/bin/python -m pytest tests/gimp
