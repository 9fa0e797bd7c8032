# The two commands of the README (run, test), the docs site and the benchmarks; every target runs
# the set-up first (scripts/setup.sh).
.PHONY: run test docs setup bench

setup:
	@scripts/setup.sh

# the main job on its default: the MuJoCo pendulum balanced by the LMI controller, headless
run: setup
	@mkdir -p out
	.venv/bin/riplmi run --save out/balance.rrd

# the whole test suite: cargo tests, the maturin build (in setup), pytest (the docs' strict build
# included, tests/test_docs.py). The cargo tests' build starts beside the set-up: it compiles the
# solver's crates while pip installs the Python dependencies, and the extension's build (which
# waits for cargo's lock) reuses them
test:
	@mkdir -p target; cargo test --release --no-run --quiet > target/test-build.log 2>&1 & b=$$!; \
	  scripts/setup.sh || { wait $$b; exit 1; }; \
	  wait $$b || { cat target/test-build.log; echo "make test: the cargo tests did not build" >&2; exit 1; }
	cargo test --release
	.venv/bin/python -m pytest -q

# the documentation site, strictly (a warning fails it), into site/
docs: setup
	NO_MKDOCS_2_WARNING=1 .venv/bin/mkdocs build --strict --site-dir site

bench: setup
	.venv/bin/riplmi bench synth
	.venv/bin/riplmi bench simulate
	.venv/bin/riplmi bench closed_loop
	.venv/bin/riplmi bench run
	.venv/bin/riplmi bench validate
	.venv/bin/riplmi bench sweep
	.venv/bin/riplmi bench signals
	.venv/bin/riplmi bench certificates
