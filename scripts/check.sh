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

# A cluster node builds the library and `run`/`eval`/`sweep` without the front ends: no
# eframe/egui/kittest, no wgpu, no Rerun. Clippy builds every target that way; the tests
# run are those whose code differs between the builds (the features are read only in
# `src/cli/`, `src/lib.rs`, `src/render/mod.rs` and `src/learn/mod.rs`): the library's
# own, the command line's (which says what this build lacks), the sweeps' and the
# cluster's. The other suites reach gated code only in `run`'s recording branches, which
# do nothing without `--save`/`--spawn`/`--connect`/`--serve`; they ran above.
step "cargo clippy and cargo test without the front ends (--no-default-features)"
cargo clippy --no-default-features --all-targets --locked -- -D warnings
cargo test --no-default-features --locked --lib --bins \
    --test cli --test sweep --test slurm --test render_reference --test network_device

# The networks on burn's wgpu backend, a feature of its own (it adds burn's GPU runtime to
# the build): the library and binary linted with it, and its outputs compared with the
# CPU's (on Mesa's lavapipe in CI). Without the front ends, which it would otherwise
# rebuild with other wgpu features.
step "cargo clippy and the network-device tests with --features learn-wgpu"
cargo clippy --no-default-features --features learn-wgpu --lib --bins --test network_device --locked -- -D warnings
cargo test --no-default-features --features learn-wgpu --test network_device --locked

step "cargo doc (warnings denied)"
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --locked

step "all checks passed"
