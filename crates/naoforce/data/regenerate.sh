#!/bin/sh
# Regenerates the bundled demo session (used by `naoforce demo`): a NAO V5 standing still,
# pulled backwards with 3 N from t = 2 s, 12 s at 60 Hz, default sensor noise, seed 1.
# Run from the repository root:  sh crates/naoforce/data/regenerate.sh
set -e
cargo run --release -q -p naoforce -- generate --scenario stand-step --force-n 3 --direction -x \
  --onset-s 2 --duration 12 --rate-hz 60 --seed 1 --model nao-v5 \
  --out crates/naoforce/data/demo-session.csv --truth crates/naoforce/data/demo-session.truth.csv
