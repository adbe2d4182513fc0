#!/bin/bash
# The families study (docs/families.md): the paper study (`vlmsearch reproduce`: its own
# calibration, the six-interface study and the search study) with 3, 4 and 5 attribute
# families, 200 paired trials per condition, then the tables and the figure.
# Run from the repository root: bash docs/families/run.sh [OUT]   (about 15 min on 2 cores)
set -euo pipefail
out=${1:-results/families}
for v in paper paper4 paper5; do
  .venv/bin/vlmsearch reproduce --set world.vocabulary=$v --trials 200 --workers 2 \
    --no-progress --out "$out/$v"
done
.venv/bin/python docs/families/study.py "$out"
