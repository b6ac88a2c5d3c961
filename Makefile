# The two set-up commands (README): `make demo` and `make test`. One shared cargo target
# directory serves `cargo test` and the maturin build, both in release.
VENV ?= .venv
BIN := $(VENV)/bin
export CARGO_TARGET_DIR ?= $(CURDIR)/target
DEMO_OUT ?= out/demo

.PHONY: demo test lint develop bench fuzz

$(BIN)/maturin:
	python3 -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet "maturin>=1.8,<2"

develop: $(BIN)/maturin
	VIRTUAL_ENV=$(abspath $(VENV)) $(BIN)/maturin develop --release --extras test,dev

demo: develop
	$(BIN)/medic demo --out $(DEMO_OUT)

test: $(BIN)/maturin
	cargo test --release -p medic-core
	$(MAKE) develop
	$(BIN)/python -m pytest -q

lint: develop
	cargo clippy --workspace --all-targets --release -- -D warnings
	cargo fmt --all --check
	$(BIN)/ruff check python tests benchmarks examples
	$(BIN)/ruff format --check python tests benchmarks examples
	$(BIN)/python -m mypy.stubtest medic._core

# Benchmarks print the README's performance tables. The `bench` extra (CHOLMOD through
# scikit-sparse) builds against Debian's libsuitesparse-dev and libopenblas-dev.
bench: $(BIN)/maturin
	VIRTUAL_ENV=$(abspath $(VENV)) $(BIN)/maturin develop --release --extras test,dev,bench
	mkdir -p out && $(BIN)/medic bench --json out/bench.json
	$(BIN)/python benchmarks/solver_convergence.py
	$(BIN)/python benchmarks/jacobian.py
	$(BIN)/python benchmarks/raycast.py
	$(BIN)/python benchmarks/aps.py
	$(BIN)/python benchmarks/registration.py
	$(BIN)/python benchmarks/perception.py
	$(BIN)/python benchmarks/control_iteration.py
	$(BIN)/python benchmarks/solve_tolerance.py
	$(BIN)/python benchmarks/pause_penalty.py

# cargo fuzz (nightly toolchain, `cargo install cargo-fuzz`): each target of fuzz/ for
# FUZZ_SECONDS, growing its corpus in fuzz/corpus/<target> (its own target dir: the sanitizer
# flags would otherwise rebuild the shared one).
FUZZ_SECONDS ?= 120
FUZZ_TARGETS := tet_mesh objective controller
fuzz:
	for target in $(FUZZ_TARGETS); do \
		env -u CARGO_TARGET_DIR cargo +nightly fuzz run $$target -- -max_total_time=$(FUZZ_SECONDS) -print_final_stats=1 \
			|| exit 1; \
	done
