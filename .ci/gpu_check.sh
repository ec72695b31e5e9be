#!/usr/bin/env bash
# GPU check, one command on a GPU machine without network (the project's .venv, with a CUDA torch,
# travels with the tree; carry runs/motion too for the training phase):
#   OUT=/path/to/out .ci/gpu_check.sh [--budget-s 480] [--device cuda:0] ...
# Writes $OUT/gpu_check.json (+ worker.log, train.log, train/); exit 0 only if no phase failed.
# Dry run of the same path on a CPU: OUT=/tmp/gc .ci/gpu_check.sh --device cpu --worlds 4 --quick
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
py="${LMA_VENV:-.venv}/bin/python"
[[ -x "$py" ]] || py=python3
exec "$py" -m lma_core.sim.gpu_check --out "${OUT:-out/gpu_check}" "$@"
