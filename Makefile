# make test | make collect | make train | make eval   (CONFIG=default|paper)
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
DOI    := $(VENV)/bin/doi
CONFIG ?= default
EPSILON ?= 0 1 2 4
DATA   ?= data/$(CONFIG)
RUN    ?= runs/$(CONFIG)

.PHONY: venv test collect train eval bench clean

venv: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $@

test: venv
	JAX_PLATFORMS=cpu MUJOCO_GL=$${MUJOCO_GL:-osmesa} $(PY) -m pytest -q -n 2 tests

collect: venv
	$(DOI) collect --config $(CONFIG) --out $(DATA)

train: venv
	$(DOI) train --data $(DATA) --config $(CONFIG) --out $(RUN) --epsilon $(EPSILON)

eval: venv
	MUJOCO_GL=$${MUJOCO_GL:-osmesa} $(DOI) eval --run $(RUN) --data $(DATA)

clean:
	rm -rf $(VENV) *.egg-info
