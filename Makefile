# shrinkfold: the README's two commands (make demo, make test) and make regen (CONTRACT).
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.shrinkfold-installed
DEMO := designs/coupons.py

.PHONY: demo test regen install lint

$(STAMP): scripts/install.sh requirements.lock pyproject.toml
	scripts/install.sh

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/shrinkfold build $(DEMO) -o build/coupons
	@echo "demo: outputs in build/coupons/ (codes.png, flat.step, film.stl, resin_*.stl, check.json)"

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	scripts/typecheck.sh

test: $(STAMP) lint
	$(BIN)/pytest -q

regen: $(STAMP)
	$(BIN)/python -m shrinkfold.regen $(if $(UPDATE),--update)
