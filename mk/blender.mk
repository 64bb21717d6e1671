# Blender extension: build, validate, install and test it in real Blender (bpy from PyPI).
# bpy 5.0.1 is Blender as a Python module for Python 3.11; it pins numpy<2, so it gets its own
# venv. scipy is deliberately NOT installed there: the extension must bring its own wheel.
# pypng only serves the tests, which read Blender's files "from outside".
# Another Blender, e.g. 5.1+ on Python 3.13 (its own venv, checked with 4.2.23 and 5.3.0):
#   make test-blender BLENDER_VENV=.venv-blender-5.3 BLENDER_PY=python3.13 BPY_SPEC=bpy==5.3.0
BLENDER_VENV ?= .venv-blender
BLENDER_BIN := $(BLENDER_VENV)/bin
BLENDER_PY ?= python3.11
BPY_SPEC ?= bpy==5.0.1 numpy>=1.26,<2
BLENDER_STAMP := $(BLENDER_VENV)/.installed-stamp
BLENDER_BUILD := build/blender
# Downloaded wheels live outside the clone, shared between clones and never committed.
VITRAIL_WHEELS ?= $(HOME)/.cache/vitrail/wheels

.PHONY: blender-venv blender-zip test-blender bench-blender blender-docs-picture

$(BLENDER_STAMP): mk/blender.mk
	$(BLENDER_PY) -m venv $(BLENDER_VENV)
	printf '*\n' > $(BLENDER_VENV)/.gitignore  # the venv ignores itself, like Python 3.13's
	$(BLENDER_BIN)/pip install -q --upgrade pip
	$(BLENDER_BIN)/pip install -q $(foreach spec,$(BPY_SPEC),'$(spec)') 'pytest>=8' 'pypng>=0.20220715'
	touch $(BLENDER_STAMP)

blender-venv: $(BLENDER_STAMP)

## make blender-zip: the extension zips in build/blender/, one per Blender range (4.2-5.0 on
## Python 3.11, 5.1+ on 3.13) and platform, each with its Python's wheels only, validated.
blender-zip: $(BLENDER_STAMP)
	$(BLENDER_BIN)/python packaging/blender/build.py --wheels $(VITRAIL_WHEELS) --output $(BLENDER_BUILD)

## make test-blender: build, install as a user would and test the extension in headless Blender.
test-blender: blender-zip
	VITRAIL_BLENDER_ZIP_DIR=$(BLENDER_BUILD) $(BLENDER_BIN)/pytest -p no:cacheprovider tests/blender

## make bench-blender: the operator's time on a 4096x4096 image in headless Blender.
bench-blender: blender-zip
	$(BLENDER_BIN)/python tests/blender/bench_operator.py \
		"$$($(BLENDER_BIN)/python packaging/blender/build.py --output $(BLENDER_BUILD) --zip-for-bpy)" \
		--size 4096

## make blender-docs-picture: render docs/images/blender.png (a Cycles scene, plain and stained).
blender-docs-picture: blender-zip
	$(BLENDER_BIN)/python tests/blender/make_docs_picture.py \
		"$$($(BLENDER_BIN)/python packaging/blender/build.py --output $(BLENDER_BUILD) --zip-for-bpy)" \
		docs/images/blender.png
