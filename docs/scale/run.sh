#!/usr/bin/env bash
# The scale study (docs/scale_study.md, issue 28): open grids 20x20, 40x40, 60x60 and 100x100 at
# the paper's candidate density (2.5 %: N = 10, 40, 90, 250) with T_max = the number of cells
# (the paper's one step per cell), and the built-in floor plans at the same density of their free
# cells with T_max = their free cells; Random, Coverage, Frontier, Greedy, `eig` (balanced) and
# `eig-global` on paired seeds (trial i uses seed i in every condition), through the normal
# study runner, one folder per world and planner: OUT/<world>/<planner>. `sparse60` is issue 28's
# own case beside them: 60x60 with N = 30 (0.83 %), T_max = 3600; `requery60` is open60 with
# search.requery_same_cell=true (a candidate may be asked again from a cell already used, so a
# second sharp look from its own cell exists: the ablation of the identity stalemate).
# Usage: bash docs/scale/run.sh OUT [PLANNERS] [WORLDS]   e.g. run.sh out "eig eig-global" "open20"
set -euo pipefail
out=${1:?usage: run.sh OUT [PLANNERS] [WORLDS]}
planners=${2:-random coverage frontier greedy eig eig-global}
worlds=${3:-open20 open40 open60 open100 sparse60 requery60 apartment office warehouse}
py=${PYTHON:-python}
# trials per world: the paper's 40 on its 20x20; 20 on 40x40 and 60x60; 10 on 100x100, on the
# sparse 60x60 and on the floor plans (the two shared cores this session had)
trials_of() { case $1 in open20) echo 40 ;; open40 | open60) echo 20 ;; *) echo 10 ;; esac; }
for world in $worlds; do
  case $world in
    sparse60)
      cells=3600
      n=30
      sets=(--set "world.width=60" --set "world.height=60") ;;
    requery60)
      cells=3600
      n=90
      sets=(--set "world.width=60" --set "world.height=60" --set "search.requery_same_cell=true") ;;
    open*)
      side=${world#open}
      cells=$((side * side))
      n=$(((cells * 25 + 500) / 1000))
      sets=(--set "world.width=$side" --set "world.height=$side") ;;
    *)
      cells=$("$py" -c "from vlmsearch.world.maps import load_map; print(load_map('builtin:$world').n_free)")
      n=$(((cells * 25 + 500) / 1000))
      sets=(--set "world.map=builtin:$world") ;;
  esac
  for planner in $planners; do
    "$py" -m vlmsearch study search "${sets[@]}" --set "world.n_candidates=$n" \
      --set "search.t_max=$cells" --conditions "$planner" --trials "$(trials_of "$world")" \
      --executor local --workers "${WORKERS:-2}" --no-progress --out "$out/$world/$planner"
  done
done
