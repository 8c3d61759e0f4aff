#!/usr/bin/env bash
# Reproduces the seed report's table (box 20 x 20 x 20, walls, radius 1, 1.5,
# 2, 5) with packgen's algorithms 1, 2 and priority over seeds 1..5, printing
# mean and standard deviation of the packing fraction per radius.
# Usage: benches/seed_table.sh [PACKGEN] [SEEDS]
set -euo pipefail
bin=${1:-target/release/packgen}
seeds=${2:-5}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
printf "%-10s %-6s %-18s %s\n" algorithm radius "phi mean +- sd" "particles (mean)"
for alg in 2 1 priority; do
  for r in 1 1.5 2 5; do
    phis=()
    ns=()
    for s in $(seq 1 "$seeds"); do
      "$bin" -q --force --algorithm "$alg" --radius "$r" --seed "$s" -o "$dir/p.h5"
      line=$(h5dump -a packing_fraction -a n_particles "$dir/p.h5" | grep -A0 "(0)" | awk '{print $2}' | tr '\n' ' ')
      phis+=("$(echo "$line" | awk '{print $1}')")
      ns+=("$(echo "$line" | awk '{print $2}')")
    done
    printf "%-10s %-6s " "$alg" "$r"
    printf "%s\n" "${phis[@]}" | awk -v n="$(printf "%s+" "${ns[@]}")" '{s+=$1; q+=$1*$1; k++} END {m=s/k; sd=sqrt(q/k-m*m); split(n,a,"+"); t=0; for(i in a) t+=a[i]; printf "%.4f +- %.4f    %.0f\n", m, sd, t/k}'
  done
done
