# imututorial: the two commands of the README are `make book` and `make test`.
# Both create .venv from environment.lock first (Python 3.11; nothing else needs to be installed).
PYTHON ?= python3
# Chapters executed at a time by `make book` and `make test` (empty: the cores, at most 4).
BOOK_JOBS ?=
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: book test test-slow lint unit fetch data-from-shared lab lock clean help
help:
	@echo "make book   execute and build the book into _build/html (fetches the data if it can)"
	@echo "make test   lint, a strict book build (executes every chapter once), then the tests"
	@echo "make test-slow  the long stability runs (marker slow; minutes each), not in make test"
	@echo "make lint   ruff check and ruff format --check (what make test runs first)"
	@echo "make unit   the tests without the book (no chapter executed, no build; minutes)"
	@echo "make fetch  download and verify the authors' recordings into data/recordings"
	@echo "make data-from-shared  fill the cache from ../shared (recordings and BROAD), verified"
	@echo "make lab    open the chapters as notebooks in JupyterLab (jupytext)"
	@echo "make lock   re-resolve environment.lock from requirements.in (needs uv)"

$(STAMP): environment.lock pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else "imututorial needs Python 3.11 (found %d.%d): set PYTHON=python3.11" % sys.version_info[:2])'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --disable-pip-version-check --quiet --require-hashes -r environment.lock
	$(BIN)/python -m pip install --disable-pip-version-check --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

book: $(STAMP)
	@$(BIN)/imututorial fetch --all --retries 1 --no-progress || echo "*** Could not fetch every data set (offline?): building the book on what is available."
	@$(BIN)/imututorial fetch --check || echo "*** The sections listed above will be skipped in this build."
	rm -rf _build/population-cache
	$(BIN)/python -m imututorial.booktools.execute $(if $(BOOK_JOBS),--jobs $(BOOK_JOBS))
	IMUTUTORIAL_BOOK_EXECUTED=_build/.jupyter_cache $(BIN)/jupyter-book build . --all
	@echo ""
	@echo "The book is in $(CURDIR)/_build/html: open file://$(CURDIR)/_build/html/index.html"

# The chapters are executed once, BOOK_JOBS at a time (default: the cores, at most 4), by
# imututorial.booktools.execute into _build/.jupyter_cache, and the build takes their outputs
# from there (IMUTUTORIAL_BOOK_EXECUTED). The strict build leaves the executed notebooks in
# _build/jupyter_execute; tests/book/test_notebooks.py reads them instead of executing the chapters
# again (and executes a chapter itself when there is no fresh build of it). Built before pytest:
# tests may read _build/html, and pytest does not delete it. The data come from the cache only
# (filled from ../shared where it exists, as `imututorial fetch --from-dir` would for a reader):
# IMUTUTORIAL_REFERENCE_DATA= switches the fallback to ../shared off, so the book tested is the
# book a reader builds. The method chapters and all-methods share one population evaluation
# (imututorial.pipelines.population.compare_methods), cached in _build/population-cache for one
# build.
test: lint
	$(MAKE) --no-print-directory data-from-shared
	rm -rf _build/html _build/.doctrees _build/jupyter_execute _build/population-cache
	IMUTUTORIAL_REFERENCE_DATA= $(BIN)/python -m imututorial.booktools.execute $(if $(BOOK_JOBS),--jobs $(BOOK_JOBS))
	IMUTUTORIAL_REFERENCE_DATA= IMUTUTORIAL_BOOK_EXECUTED=_build/.jupyter_cache $(BIN)/jupyter-book build . --all -W -n --keep-going
	@echo "Book built strictly: $(CURDIR)/_build/html/index.html"
	IMUTUTORIAL_REFERENCE_DATA= $(BIN)/python -m pytest -n 2 --dist loadfile --durations=30

lint: $(STAMP)
	$(BIN)/ruff check imututorial tests benchmarks
	$(BIN)/ruff format --check imututorial tests benchmarks

# The tests that need neither the executed chapters nor the built book (marker notebooks and
# browser left out), on the cache filled from ../shared as `make test` does.
unit: $(STAMP)
	$(MAKE) --no-print-directory data-from-shared
	IMUTUTORIAL_REFERENCE_DATA= $(BIN)/python -m pytest -n 2 --dist loadfile -m "not slow and not notebooks and not browser"

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow

fetch: $(STAMP)
	$(BIN)/imututorial fetch

lab: $(STAMP)
	$(BIN)/jupyter lab book/

lock:
	uv pip compile requirements.in --generate-hashes --python-version 3.11.7 \
	  --python-platform x86_64-manylinux_2_28 -o environment.lock

clean:
	rm -rf _build

# Fill the cache from the reference copies beside the checkout (developers' and CI machines), so
# that a build with IMUTUTORIAL_REFERENCE_DATA= reads every data set from the cache, as a reader's.
SHARED ?= ../shared
data-from-shared: $(STAMP)
	@if [ -d $(SHARED)/data ]; then $(BIN)/imututorial fetch --from-dir $(SHARED)/data; else echo "no $(SHARED)/data"; fi
	@if [ -d $(SHARED)/datasets/broad ]; then $(BIN)/imututorial fetch broad --from-dir $(SHARED)/datasets/broad; else echo "no $(SHARED)/datasets/broad"; fi
