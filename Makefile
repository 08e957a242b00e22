# The README's two commands: `make book` (the main job) and `make test` (the suite).
SHELL := /bin/bash
PY := .venv/bin/python
JOBS ?= 2
# empty: each experiment's own `book_seeds`; or a count (SEEDS=7) or a list (SEEDS=5,6)
SEEDS ?=
# experiments whose pages the book shows (notebooks/NN_*.py, in the same order)
EXPERIMENTS := reacher_fixed reacher_random mover flappy mario
BOOK_NOTEBOOKS := notebooks/01_reacher_fixed.py notebooks/02_reacher_random.py notebooks/03_obstacle.py notebooks/04_flappy.py notebooks/05_mario.py
export SDL_VIDEODRIVER := dummy
export PYTHONHASHSEED := 0

.PHONY: venv book pages results test test-fast lint format lock benchmark clean-book book-check

venv: .venv/.installed

# A fresh venv from the lock, the Mario emulator (its own lock: it needs
# --ignore-requires-python on 3.11), Ray for `--backend ray` (its own lock: its other
# requirements are in environment.lock), Minari and TensorBoard for `rse imitate` (the
# same way: environment-extras.lock), then the package itself (no dependency resolution).
.venv/.installed: environment.lock environment-mario.lock environment-ray.lock environment-extras.lock pyproject.toml
	python3 -m venv .venv
	.venv/bin/pip install --quiet --require-hashes -r environment.lock
	.venv/bin/pip install --quiet --require-hashes --no-deps --ignore-requires-python \
	  -r environment-mario.lock
	.venv/bin/pip install --quiet --require-hashes --no-deps -r environment-ray.lock
	.venv/bin/pip install --quiet --require-hashes --no-deps -r environment-extras.lock
	.venv/bin/pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

# Train what the default profile is missing from the results store (finished runs are
# skipped, so this is a no-op on a fresh clone with the committed results).
results: venv
	@for e in $(EXPERIMENTS); do \
	  $(PY) -m rse run $$e --profile default $(if $(SEEDS),--seeds $(SEEDS)) --jobs $(JOBS) || exit 1; \
	done

# Train what the default profile is missing, then draw every page from it.
book: results pages

# Execute every notebook at the default profile from the results store as it is (nothing
# is trained: rewards with missing runs are left out, their claims pending), then build
# the HTML book offline.
pages: venv
	@mkdir -p book/_executed
	@for nb in $(BOOK_NOTEBOOKS); do \
	  name=$$(basename $$nb .py); \
	  .venv/bin/jupytext --quiet --to ipynb --output book/_executed/$$name.src.ipynb $$nb && \
	  RSE_TRAIN=0 $(PY) -m papermill -k python3 --cwd . book/_executed/$$name.src.ipynb book/_executed/$$name.ipynb \
	    -p profile default $(if $(SEEDS),-p seeds "$(SEEDS)") -p figures_dir book/figures/$$name || exit 1; \
	  rm book/_executed/$$name.src.ipynb; \
	  $(PY) -c "import sys; from pathlib import Path; from rse import book; \
	    out = Path('book/_executed/$$name.ipynb'); book.remove_injected_parameters(out); \
	    m = book.page_figures_missing(Path('$$nb'), out); \
	    sys.exit(m and 'error: ' + m)" || exit 1; \
	done
	@mkdir -p book/_generated
	$(PY) -c "from pathlib import Path; from rse.book import experiments_table; \
	  Path('book/_generated/experiments.md').write_text(experiments_table(Path('notebooks')))"
	$(PY) -c "from pathlib import Path; from rse.book import later_methods, scoreboard, scoreboard_tally, seed_plans; \
	  Path('book/_generated/scoreboard.md').write_text(scoreboard(Path('data/results'))); \
	  Path('book/_generated/tally.md').write_text(scoreboard_tally(Path('data/results'))); \
	  Path('book/_generated/later_methods.md').write_text(later_methods(Path('data/results'))); \
	  Path('book/_generated/seed_plans.md').write_text(seed_plans(Path('data/results')))"
	$(PY) -c "from pathlib import Path; from rse.book import book_cost_sentence; \
	  Path('book/_generated/book_cost.md').write_text(book_cost_sentence(Path('data/results')))"
	$(PY) -c "from pathlib import Path; from rse.book import profile_costs; \
	  Path('book/_generated/profile_costs.md').write_text(profile_costs(Path('data/results')))"
	.venv/bin/jupyter-book build book -W --keep-going
	$(PY) -c "import sys; from pathlib import Path; from rse.book import html_defects; \
	  d = html_defects(Path('book/_build/html')); print(*d, sep='\n'); sys.exit(bool(d))"
	@echo "book: book/_build/html/index.html"

# Every page of the built book (`make pages` first) in headless Chromium, at a desktop's
# and a phone's viewport: screenshots in book/_build/screens and the layout defects a
# reader would see (rse.book_check). Not part of `test`: it needs the built book and a
# browser, Debian's Chromium (installed here when root: Playwright's own browser download
# cannot work) driven by Playwright from its own lock.
book-check: .venv/.book-check
	@if ! command -v chromium >/dev/null; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium || exit 1; \
	  else \
	    echo "error: book-check needs Chromium: run 'apt-get install -y chromium' as root" >&2; exit 2; \
	  fi; \
	fi
	$(PY) -m rse.book_check book/_build/html

# Playwright (no browser of its own) into the venv, from its lock
.venv/.book-check: environment-book.lock .venv/.installed
	.venv/bin/pip install --quiet --require-hashes -r environment-book.lock
	touch $@

# Two pytest workers, one per core of the machines we run on (a test that starts a Ray
# cluster shares a group with the others: one at a time). The 15 slowest tests are
# listed at the end, to keep the suite's time in view (its budget: README).
test: venv
	.venv/bin/ruff check .
	$(PY) -m pytest -n 2 --dist loadgroup --durations=15

# For development: the suite without the notebooks, the slow tests (training for more
# than a few seconds) and the integration tests (the CLI, a driver or Ray in another
# process), in under 3 minutes on 2 idle cores (CONTRIBUTING). CI runs `make test`.
test-fast: venv
	.venv/bin/ruff check .
	$(PY) -m pytest -n 2 --dist loadgroup -m "not slow and not notebook and not integration" --durations=10

lint: venv
	.venv/bin/ruff check . && .venv/bin/ruff format --check rse tests benchmarks

format: venv
	.venv/bin/ruff format rse tests benchmarks notebooks && .venv/bin/ruff check --fix .

# Re-pin every dependency (needs pip-tools outside the venv).
lock:
	pip-compile --generate-hashes --allow-unsafe --strip-extras -o environment.lock requirements.in

benchmark: venv
	$(PY) benchmarks/throughput.py

clean-book:
	rm -rf book/_build book/_executed book/figures book/_generated
