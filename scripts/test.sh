#!/usr/bin/env bash
# Sets up and runs the whole test suite: lints, the Rust core's tests
# (shader validation, kernels, GPU renders on lavapipe) and pytest against
# the installed wheel.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
# Zero skips: a skipped or xfailed pytest test fails the run (tests/conftest.py),
# and the Rust GPU tests fail without an adapter (FACERELIGHT_ALLOW_NO_GPU unset).
export FACERELIGHT_NO_SKIPS=1
unset FACERELIGHT_ALLOW_NO_GPU
command -v vulkaninfo >/dev/null && vulkaninfo --summary 2>/dev/null | grep -E "deviceName|driverName" || true

echo "== lints"
cargo fmt --all -- --check
.venv/bin/ruff check python tests benches
.venv/bin/ruff format --check python tests benches
.venv/bin/mypy python/facerelight
# python/facerelight/_core.pyi against the extension just built and installed,
# so the stubs cannot drift from the binding (no allowlist is needed: pyo3's
# classes, which cannot be subclassed, are @final in the stubs).
.venv/bin/python -m mypy.stubtest facerelight._core
cargo clippy --release -p facerelight-core -p facerelight-py -p facerelight-bench --all-targets -- -D warnings

echo "== docs: the measured pages against benches/results, the API reference (pdoc)"
.venv/bin/python benches/docs.py --check
api_docs="$(mktemp -d)"
.venv/bin/python benches/docs.py --api "$api_docs"
rm -rf "$api_docs"

echo "== cargo test"
cargo test --release -p facerelight-core
cargo bench --no-run -p facerelight-bench 2>&1 | tail -n 2

echo "== pytest (installed wheel, not the source tree)"
cd tests
../.venv/bin/python -m pytest -c ../pyproject.toml --rootdir=.. -q -p no:cacheprovider .
