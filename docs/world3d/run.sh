#!/bin/bash
# The 3D reader's measurements (docs/world3d_perception.md): its confusion on 1050 held-out
# crops, then the six-interface study on 500 3D targets and its table.
# Run from the repository root: bash docs/world3d/run.sh [OUT]   (about 3 min on 2 cores)
set -euo pipefail
out=${1:-results/world3d-interface}
.venv/bin/python docs/world3d/confusion.py --n 1050 --seed 1
.venv/bin/vlmsearch study interface --set world.engine=miniworld --set world.vocabulary=3d \
  --n-targets 500 --seed 0 --yes --no-progress --out "$out"
.venv/bin/python - "$out" <<'PY'
import sys

import pandas as pd

cols = ["interface", "attribute", "accuracy", "nll", "brier", "ece", "fcr", "coverage", "n"]
m = pd.read_csv(f"{sys.argv[1]}/metrics.csv")[cols]
m.round(3).to_csv("docs/world3d/interfaces.csv", index=False)
print(m.round(3).to_string(index=False))
PY
