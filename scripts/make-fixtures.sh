#!/usr/bin/env bash
# Regenerates every fixture under fixtures/ with the project's own renderer.
# Deterministic: same binary, same seeds → same images. Usage: make fixtures
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q
ts=./target/release/tendonscope
rm -rf fixtures/paper-grid fixtures/sweep fixtures/hard fixtures/chessboard
# The paper's grid: home + θ ∈ {10,30,50}° × 8 ϕ, no-slack lengths (PNG, lossless).
$ts render --out fixtures/paper-grid --trajectory grid --seed 11 --noise 1.5 --format png
# 1 s at 200 Hz of smooth motion over θ 0–90° and all ϕ (JPEG q90: 400 noisy PNGs would not fit in the 25 MB budget).
$ts render --out fixtures/sweep --trajectory sweep --duration-s 1 --rate-hz 200 --seed 12 --noise 1.5 --format jpg --jpeg-quality 90
# Hard cases with a closer rig; then break two frames on purpose.
$ts render --out fixtures/hard --configs fixtures/hard-configs.csv --distance-mm 330 --aim-z-mm 50 \
  --seed 13 --light-azimuth-deg 20 --format png
printf 'this is not an image\n' > fixtures/hard/left/000007.png   # corrupt image file
rm fixtures/hard/right/000008.png                                  # missing right image
# Chessboard pairs (9x6 inner corners, 20 mm squares) for calibration tests.
$ts render --out fixtures/chessboard --chessboard 14 --seed 14 --format jpg --jpeg-quality 95 --background gradient
du -sh fixtures
