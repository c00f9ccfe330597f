# Two commands for a fresh machine:  make demo   and   make test
# Both go through `make venv`, which builds .venv from the pinned requirements and is a no-op
# when .venv is up to date (its stamp is newer than every file it was built from).

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.umvic-stamp
OUT    ?= out
PYTEST_ARGS ?=

.PHONY: venv test demo bench lock clean

venv: $(STAMP)

$(STAMP): requirements.txt requirements.lock setup.py setup.cfg pyproject.toml package.xml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt -c requirements.lock
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@test -x $(VENV)/bin/umvic_controller || { echo "console scripts missing from $(VENV)/bin" >&2; exit 1; }
	@touch $(STAMP)

test: venv
	$(PY) -m pytest -q $(PYTEST_ARGS)

demo: venv
	$(PY) -m umvic_ros.demo --out $(OUT)/demo

bench: venv
	$(VENV)/bin/umvic_bench step --json $(OUT)/bench_step.json

# Re-pin requirements.lock from what .venv holds now (after editing requirements.txt).
lock: venv
	$(PY) -c "import importlib.metadata as m; \
	  rows = sorted({f\"{d.metadata['Name']}=={d.version}\" for d in m.distributions() \
	    if str(d._path).endswith('.dist-info') and d.metadata['Name'].lower() not in ('pip', 'setuptools', 'umvic_ros', 'umvic-ros')}, key=str.lower); \
	  open('requirements.lock', 'w').write('# Every package the venv holds, pinned (used as pip constraints by make venv).\n# Regenerate: make lock\n' + '\n'.join(rows) + '\n')"

clean:
	rm -rf $(VENV) $(OUT) build *.egg-info
