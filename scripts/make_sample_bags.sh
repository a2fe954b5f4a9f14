#!/usr/bin/env bash
# Regenerates the sample bags of bags/ (listed in bags/README.md). Each is the roll of the
# exact generator with a fixed seed and start time (`gyro-errors roll-bag`), replayed
# offline through the instruments and the error estimator (`gyro-errors replay
# --copy-input`): no ROS transport, no clock, no thread, so the same library versions give
# the same bytes.
#
#   scripts/make_sample_bags.sh [--out DIR] [NAME ...]
#
# NAME: roitenberg_angle, rivkin_rate, harmonic (default: all three); DIR: default bags/.
# An existing bag of the same name in DIR is replaced. Runs with $PYTHON (default python3)
# and the checkout on PYTHONPATH, so the dev venv works without an install.
set -euo pipefail

repo=$(cd -- "$(dirname -- "${BASH_SOURCE[0]}")/.." && pwd)
python=${PYTHON:-python3}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export PYTHONPATH="$repo${PYTHONPATH:+:$PYTHONPATH}"

out="$repo/bags"
names=()
while [ $# -gt 0 ]; do
    case $1 in
        --out) out=$2; shift 2 ;;
        -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
        *) names+=("$1"); shift ;;
    esac
done
[ ${#names[@]} -gt 0 ] || names=(roitenberg_angle rivkin_rate harmonic)
mkdir -p "$out"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

gyro_errors() { "$python" -m gyro_nodes.cli "$@"; }

# Roitenberg's angle-form roll (MODELS.md 1.1) and his three instruments, with the
# parameters of config/demo.yaml (the gyro-pendulum's a_H = 0.006 of the paper).
roitenberg_angle() {
    gyro_errors roll-bag "$tmp/$1" --namespace roitenberg --roll form=angle \
        --roll variance=0.03 --roll mu=0.1 --roll nu=0.8 --rate 10 --duration 1200 \
        --seed 2 --chunk-s 60
    gyro_errors replay "$tmp/$1" --out "$2" --copy-input \
        --models gyrostabilizer gyropendulum gyrocompass \
        --param-file "$repo/config/demo.yaml" --publish-hz 0.1 --chunk-s 60
}

# Rivkin's rate-form roll (MODELS.md 1.2): only the rate is sampled; the gyrotachometer.
rivkin_rate() {
    gyro_errors roll-bag "$tmp/$1" --namespace rivkin --roll form=rate \
        --roll variance=22.1e-4 --roll mu=0.1 --roll lam=0.8 --rate 20 --duration 600 \
        --seed 1 --chunk-s 60
    gyro_errors replay "$tmp/$1" --out "$2" --copy-input --models gyrotachometer \
        --param-file "$repo/config/demo.yaml" --publish-hz 0.1 --chunk-s 60
}

# Regular roll (MODELS.md 1.3): 10 deg at 0.8 rad/s; the gyrotachometer and the
# gyrostabilizer in their steady state.
harmonic() {
    gyro_errors roll-bag "$tmp/$1" --namespace harmonic --roll form=harmonic \
        --roll amplitude=0.17453292519943295 --roll omega=0.8 --rate 10 --duration 600 \
        --seed 1 --chunk-s 60
    gyro_errors replay "$tmp/$1" --out "$2" --copy-input \
        --models gyrotachometer gyrostabilizer \
        --param-file "$repo/config/demo.yaml" --publish-hz 0.1 --chunk-s 60
}

for name in "${names[@]}"; do
    case $name in
        roitenberg_angle|rivkin_rate|harmonic) ;;
        *) echo "unknown sample bag: $name (roitenberg_angle, rivkin_rate, harmonic)" >&2
           exit 2 ;;
    esac
    rm -rf "${out:?}/$name"
    "$name" "$name" "$out/$name"
    echo
done
