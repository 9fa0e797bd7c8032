# The two commands of the README; both run the set-up first (scripts/setup.sh).
.PHONY: run test setup bench

setup:
	@scripts/setup.sh

# the main job on its default: the MuJoCo pendulum balanced by the LMI controller, headless
run: setup
	@mkdir -p out
	.venv/bin/riplmi run --save out/balance.rrd

# the whole test suite: cargo tests, the maturin build (in setup), pytest
test: setup
	cargo test --release
	.venv/bin/python -m pytest -q

bench: setup
	.venv/bin/riplmi bench synth
	.venv/bin/riplmi bench simulate
	.venv/bin/riplmi bench closed_loop
	.venv/bin/riplmi bench validate
	.venv/bin/riplmi bench sweep
