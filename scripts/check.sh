#!/usr/bin/env bash
# The project's one check: formatting, lints with warnings denied on every target, the
# tests (unit, integration and doc tests) and the docs with warnings denied.
# `.ci/run` runs exactly this; run it before every commit.
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n==> %s\n' "$*"; }

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy (all targets, warnings denied)"
cargo clippy --all-targets --locked -- -D warnings

step "cargo test"
cargo test --all-targets --locked
cargo test --doc --locked

step "cargo doc (warnings denied)"
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --locked

step "all checks passed"
