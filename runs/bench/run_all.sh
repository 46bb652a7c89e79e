#!/bin/sh
# The committed benchmark (runs/bench/results/bench.*, stages.*, summary.md, paper_phases.*):
# every configuration one after the other, nothing else running on the machine. About 7 minutes
# on 2 cores.
set -e
cd "$(dirname "$0")/../.."
B="python runs/bench/bench.py --append"
rm -f runs/bench/results/bench.json
$B --grids w19_0.125,w142_1,w142_0.5 --presets mg,lu,lu_v1 --ranks 1,2
$B --grids w19_0.125,w142_1 --presets fieldsplit_hypre --ranks 1,2
$B --grids w142_0.25 --presets mg,lu --ranks 1,2
# lu at 0.125 d (1.3M unknowns on the half width) is not run: see docs/solvers.md
$B --grids w142_0.125 --presets mg --ranks 1,2 --timeout 1800
python runs/bench/stages.py
python runs/bench/summary.py   # the table docs/solvers.md quotes (tests/test_docs.py)
python runs/bench/paper_phases.py --ranks 1,2   # the paper's scenes phase by phase (numerics.md)
