# Two commands do everything on a fresh Debian 12 machine (run as root, or with sudo):
#   make demo   set up, then run the main job on a built-in default
#   make test   set up, then run the test suite
# Both are idempotent: the set-up is skipped when nothing changed.
# make docs regenerates the reference pages and the outputs quoted in README and the guides.

PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
SUDO    := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
# lammps and openmpi-bin: prepare/compress --engine lammps [--ranks K] (docs/scale.md)
APT_PKGS := libsuitesparse-dev libopenblas0-pthread lammps openmpi-bin

.PHONY: setup demo test validate docs clean system-packages petsc

setup: $(STAMP)

system-packages:
	@if ! dpkg -s $(APT_PKGS) >/dev/null 2>&1; then \
	  echo "installing system packages: $(APT_PKGS)"; \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $(APT_PKGS); \
	fi

$(STAMP): pyproject.toml | system-packages
	@[ -x $(BIN)/python ] || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip setuptools wheel
	$(BIN)/python -m pip install -q -e '.[all,cholmod]' || \
	  { echo "scikit-sparse did not build: installing without CHOLMOD (SciPy fallback)"; \
	    $(BIN)/python -m pip install -q -e '.[all]'; }
	@touch $(STAMP)

demo: setup
	$(BIN)/quasistatic demo

test: setup
	$(BIN)/ruff check --quiet .
	$(BIN)/python -m pytest -q

validate: setup
	$(BIN)/python -m pytest -q -m slow

docs: setup
	$(BIN)/python docs/build_reference.py
	$(BIN)/python docs/regenerate_outputs.py

# The distributed solver (docs/scale.md): petsc4py has no wheel, so PETSc is built from source
# against the system MPI and BLAS (about 45 min on 2 cores; not part of setup or CI).
PETSC_VERSION ?= 3.26.2
PETSC4PY_VERSION ?= 3.26.1
PETSC_STAMP := $(VENV)/.petsc-installed
petsc: $(PETSC_STAMP)

$(PETSC_STAMP): | setup
	@dpkg -s openmpi-bin libopenmpi-dev >/dev/null 2>&1 || \
	  { $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq openmpi-bin libopenmpi-dev; }
	$(BIN)/python -m pip install -q cython mpi4py
	PETSC_CONFIGURE_OPTIONS="--with-fc=0 --with-x=0 --with-cuda=0 --with-hip=0 COPTFLAGS=-O2 CXXOPTFLAGS=-O2" \
	  nice -n 19 $(BIN)/python -m pip install -v petsc==$(PETSC_VERSION)
	PETSC_DIR=$$($(BIN)/python -c 'import petsc; print(petsc.get_petsc_dir())') \
	  nice -n 19 $(BIN)/python -m pip install --no-build-isolation -v petsc4py==$(PETSC4PY_VERSION)
	@touch $(PETSC_STAMP)

clean:
	rm -rf $(VENV) build *.egg-info
