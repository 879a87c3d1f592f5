# make test | make collect | make train | make eval | make export   (CONFIG=default|paper; ARGS='--no-video' etc. are added to the doi command)
# make dads                          off-DADS skills online + MPC over them (DADS_CONFIG=default|ant; DADS_ARGS for `doi dads train`)
# make venv [CUDA=12] [VENV=path]   the virtual environment: requirements.lock's exact pins, then this project
# make lock                          rewrite requirements.lock from the venv (run on Python 3.11)
# docs/INSTALL.md says what each step installs and how long it takes.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
DOI    := $(VENV)/bin/doi
CUDA   ?=
CONFIG ?= default
EPSILON ?= 0 1 2 4
DATA   ?= data/$(CONFIG)
RUN    ?= runs/$(CONFIG)
ARGS   ?=
DADS_CONFIG ?= default
DADS_RUN    ?= runs/dads-$(DADS_CONFIG)
DADS_ARGS   ?=
# One stamp per flavour: `make venv CUDA=12` on a CPU venv adds the CUDA wheels instead of finding it up to date.
STAMP  := $(VENV)/.installed$(if $(CUDA),-cuda$(CUDA))

# MuJoCo's GL backend (MUJOCO_GL) is not forced here: a backend whose library is missing makes `import mujoco` fail.
# tests/conftest.py and `doi eval` each try osmesa and egl in a separate Python and fall back to MUJOCO_GL=disabled
# (the rendering tests skip, eval writes no videos). Set MUJOCO_GL yourself to choose; it is checked the same way.

.PHONY: venv lock test collect train eval export dads clean

venv: $(STAMP)

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.lock
	$(PY) -m pip install -q --no-deps -e .
ifneq ($(CUDA),)
	$(PY) -m pip install -q -e '.[cuda$(CUDA)]'
endif
	touch $@

lock: $(STAMP)
	{ grep '^#' requirements.lock; \
	  { $(PY) -m pip freeze --exclude-editable | grep -viE '^(jax|jaxlib)=='; \
	    $(PY) -m pip freeze | grep -iE '^(jax|jaxlib)==' | sed "s/$$/; python_version < '3.12'/"; \
	    grep "python_version >= '3.12'" requirements.lock; } | LC_ALL=C sort -f -t= -k1,1; } > requirements.lock.tmp
	mv requirements.lock.tmp requirements.lock

test: venv
	JAX_PLATFORMS=cpu $(PY) -m pytest -q -rs -n 2 tests

collect: venv
	$(DOI) collect --config $(CONFIG) --out $(DATA) $(ARGS)

train: venv
	$(DOI) train --data $(DATA) --config $(CONFIG) --out $(RUN) --epsilon $(EPSILON) $(ARGS)

eval: venv
	$(DOI) eval --run $(RUN) --data $(DATA) $(ARGS)

export: venv
	$(DOI) export --run $(RUN) --data $(DATA) $(ARGS)

dads: venv
	$(DOI) dads train --config $(DADS_CONFIG) --out $(DADS_RUN) $(DADS_ARGS)
	$(DOI) dads plan --run $(DADS_RUN)

clean:
	rm -rf $(VENV) *.egg-info
