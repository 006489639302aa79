#!/usr/bin/env bash
# Submits a sharded sweep to Slurm: an array of N shard tasks (sweep-array.sbatch) and, once every
# task has succeeded (--dependency=afterok), one job that merges them into $OUT/merged/.
# Prints "<array job id> <merge job id>". Same parameters as sweep-array.sbatch (N, OUT, SWEEP,
# SCENARIO, BUNDLE, SWEEP_ARGS), plus CPUS (threads per task, default 1).
#
# After a partial failure: `sweep merge --check $OUT/shard-*` lists the missing K; resubmit just
# those with `sbatch --array=<K-1,...> ... sweep-array.sbatch`, then rerun the merge.
set -euo pipefail
: "${N:?set N, the number of shards}"
: "${OUT:?set OUT, the output root}"
SWEEP="${SWEEP:-$(command -v sweep || true)}"
if [ -z "$SWEEP" ] || [ ! -x "$SWEEP" ]; then
  echo "set SWEEP to the sweep binary (none on PATH)" >&2
  exit 2
fi
case "$N" in ''|*[!0-9]*|0) echo "N must be a positive whole number, got '$N'" >&2; exit 2 ;; esac
if [ -n "${SCENARIO:-}" ] && [ ! -f "$SCENARIO" ]; then echo "no scenario file $SCENARIO" >&2; exit 2; fi
if [ -n "${BUNDLE:-}" ] && [ ! -f "$BUNDLE" ]; then echo "no bundle file $BUNDLE" >&2; exit 2; fi
here="$(cd "$(dirname "$0")" && pwd)"
mkdir -p "$OUT"
export N OUT SWEEP SCENARIO="${SCENARIO:-}" BUNDLE="${BUNDLE:-}" SWEEP_ARGS="${SWEEP_ARGS:-}"
array=$(sbatch --parsable --array=0-$((N - 1)) --cpus-per-task="${CPUS:-1}" \
  --output="$OUT/shard-%a.log" --export=ALL "$here/sweep-array.sbatch")
merge=$(sbatch --parsable --dependency=afterok:"$array" --job-name=gustsweep-merge \
  --output="$OUT/merge.log" --export=ALL \
  --wrap "\"\$SWEEP\" merge --quiet --out \"\$OUT/merged\" \"\$OUT\"/shard-*/")
echo "$array $merge"
