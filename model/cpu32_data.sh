#!/usr/bin/env bash
# The cpu32 run's data (README.md, "Continuing the cpu32 run"): rig-sim training and
# validation sets of 48 px samples with 32 images each, and the noise-free Lambertian check set.
#
#   model/cpu32_data.sh target/release/rig-sim            # writes model/data/cpu32/
#
# The mix, from first principles (no DiLiGenT data is used for any choice):
# - lights: DiLiGenT-like distant layouts (`mixed` with --max-polar 55: a polar cap of 0-55 deg
#   50 %, the jittered 12 x 8 DiLiGenT-like grid 30 %, a ring 20 %), plus a ring set like the
#   16-LED rig and a noise-free grid set. Over all: cap 27 %, grid 35 %, ring 38 %.
# - materials (weights dark,metal,plastic,ceramic,matte = 0.10,0.25,0.30,0.15,0.20): real
#   parts are mostly painted or plastic dielectrics, matte and ceramic surfaces, and machined
#   metal (polished, brushed, metallic paint); dark parts are a minority, not rig-sim's
#   default 25 % dark + 30 % metal. rig-sim has no "painted" class: painted surfaces are
#   dielectrics with a diffuse base and a clear coat, which is what its plastic class renders.
# - noise: rig-sim's random sensors (ideal 10 %, 8-bit 20 %, 12-bit 40 %, 16-bit 30 %) on the
#   mixed and ring sets; the grid set is noise-free (--no-noise), so about 26 % of all samples
#   are clean.
# Validation: the same three commands with other seeds and fewer samples.
set -euo pipefail

RIG_SIM=${1:?usage: cpu32_data.sh RIG_SIM [OUT]}
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
OUT=${2:-$HERE/data/cpu32}
N_MIXED=${N_MIXED:-3000}
N_RING=${N_RING:-1500}
N_CLEAN=${N_CLEAN:-1000}
VAL_DIV=${VAL_DIV:-20}          # validation sets: 1/20 of the training counts
THREADS=${THREADS:-2}
MATERIALS=(0.10 0.25 0.30 0.15 0.20)   # dark metal plastic ceramic matte (5 separate values)
COMMON=(--images 32 --size 48 --materials "${MATERIALS[@]}" --threads "$THREADS")
mkdir -p "$OUT"
T0=$(date +%s)
stamp() { echo "$1 $(( $(date +%s) - T0 ))s" | tee -a "$OUT/timings.txt"; }
: > "$OUT/timings.txt"

gen() {  # name samples seed args...
  local name=$1 n=$2 seed=$3
  shift 3
  if [ ! -f "$OUT/$name/dataset.json" ]; then
    nice -n 19 "$RIG_SIM" dataset --out "$OUT/$name" --samples "$n" --seed "$seed" "${COMMON[@]}" "$@"
  fi
  stamp "$name"
}

gen train-mixed "$N_MIXED" 101 --lights mixed --max-polar 55
gen train-ring "$N_RING" 102 --lights ring
gen train-clean "$N_CLEAN" 103 --lights diligent --no-noise
gen val-mixed $(( N_MIXED / VAL_DIV )) 201 --lights mixed --max-polar 55
gen val-ring $(( N_RING / VAL_DIV )) 202 --lights ring
gen val-clean $(( N_CLEAN / VAL_DIV )) 203 --lights diligent --no-noise
if [ ! -f "$OUT/check-lambertian/dataset.json" ]; then
  (cd "$HERE" && nice -n 19 python3 -m mtpscnn.data lambertian --out "$OUT/check-lambertian" \
    --samples 100 --images 32 --size 48 --seed 11)
fi
stamp check-lambertian
du -sh "$OUT"/* | tee -a "$OUT/timings.txt"
