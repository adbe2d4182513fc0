#!/usr/bin/env bash
# The map study (docs/map_study.md): the paper's seven conditions plus frontier and greedy on
# each built-in floor plan and on an open grid of the same free area, paired seeds, through
# the normal study runner. T_max is the map's number of free cells (the paper's one step per
# cell); N = 10 candidates as in the paper. Usage: bash docs/maps/run.sh OUT [TRIALS]
set -euo pipefail
out=${1:?usage: run.sh OUT [TRIALS]}
trials=${2:-40}
# the seven paper conditions (`--conditions paper`) spelled out, then the two field baselines
conditions=random,coverage,eig:alpha=1:beta=0,eig:alpha=0.75:beta=0.25,eig:alpha=0.5:beta=0.5
conditions+=,eig:alpha=0.25:beta=0.75,eig:alpha=0:beta=1,frontier,greedy
for name in apartment office warehouse; do
  read -r free side < <(python -c "
from vlmsearch.world.maps import load_map
p = load_map('builtin:$name'); print(p.n_free, round(p.n_free ** 0.5))")
  vlmsearch study search --set "world.map=builtin:$name" --set "search.t_max=$free" \
    --conditions "$conditions" --trials "$trials" --executor local --out "$out/$name"
  vlmsearch study search --set "world.width=$side" --set "world.height=$side" \
    --set "search.t_max=$free" --conditions "$conditions" --trials "$trials" \
    --executor local --out "$out/open-$name"
done
python docs/maps/combine.py "$out"
