#!/usr/bin/env bash
# One gustsweep shard per Slurm array task (task i runs shard i+1 of N into $OUT/shard-<K>/).
# Submit it with deploy/slurm/submit.sh, which also queues the merge as a dependent job; or by hand:
#   sbatch --array=0-$((N-1)) --export=ALL,N=8,OUT=/scratch/run1,SCENARIO=scenarios/large.toml \
#          deploy/slurm/sweep-array.sbatch
#
# Parameters (environment):
#   N         number of shards (required; the array must be 0..N-1)
#   OUT       output root (required; shard K writes $OUT/shard-K)
#   SWEEP     the sweep binary (default: `sweep` on PATH)
#   SCENARIO  scenario file (optional), BUNDLE bundle JSON (optional, default: the embedded one)
#   SWEEP_ARGS further arguments for every shard (optional, e.g. "--precision f32")
# Threads per task: SLURM_CPUS_PER_TASK (set with --cpus-per-task).
#SBATCH --job-name=gustsweep
#SBATCH --cpus-per-task=1
set -euo pipefail
: "${N:?set N, the number of shards}"
: "${OUT:?set OUT, the output root}"
: "${SLURM_ARRAY_TASK_ID:?run this script as a Slurm array task (sbatch --array=0-$((N-1)))}"
SWEEP="${SWEEP:-sweep}"
K=$((SLURM_ARRAY_TASK_ID + 1))
if [ "$K" -gt "$N" ]; then
  echo "array task $SLURM_ARRAY_TASK_ID is beyond N = $N shards" >&2
  exit 2
fi
dir="$OUT/shard-$K"
# A rerun of a finished shard (complete result of this very shard) is skipped, so resubmitting the
# whole array after a partial failure only redoes what is missing.
if [ -f "$dir/scenarios.csv" ] && grep -q "\"shard\": \"$K/$N\"" "$dir/run.json" 2>/dev/null; then
  echo "shard $K/$N already complete in $dir: skipped"
  exit 0
fi
args=(--shard "$K/$N" --out "$dir" --quiet --threads "${SLURM_CPUS_PER_TASK:-1}")
if [ -n "${SCENARIO:-}" ]; then args+=(--scenario "$SCENARIO"); fi
if [ -n "${BUNDLE:-}" ]; then args+=(--model "$BUNDLE"); fi
# shellcheck disable=SC2086  # SWEEP_ARGS is a list of words by design
exec "$SWEEP" "${args[@]}" ${SWEEP_ARGS:-}
