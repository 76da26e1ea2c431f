# shrinkfold: the README's two commands (make demo, make test) and make regen (CONTRACT).
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.shrinkfold-installed
DEMO := designs/bowl.py
DEMO_OUT := build/$(basename $(notdir $(DEMO)))

.PHONY: demo test regen install lint

$(STAMP): scripts/install.sh requirements.lock pyproject.toml
	scripts/install.sh

install: $(STAMP)

demo: $(STAMP)
	scripts/install_workbench.sh
	$(BIN)/shrinkfold build $(DEMO) -o $(DEMO_OUT)
	@echo "demo: outputs in $(DEMO_OUT)/ (report.html, codes.png, fold.gif, error_map.png, sections.png, metrics.json, flat.step, design.scad, film.stl, resin_*.stl, check.json); FreeCAD workbench: Shrinkfold"

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	scripts/typecheck.sh

test: $(STAMP) lint
	$(BIN)/pytest -q
	$(BIN)/python -m shrinkfold.regen

regen: $(STAMP)
	$(BIN)/python -m shrinkfold.regen $(if $(UPDATE),--update)
