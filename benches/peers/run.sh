#!/usr/bin/env bash
# Engine against its same-work peers (benches/peers/README.md), interleaved, one machine, one hour.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PY:-/tmp/peers/bin/python}
THREADS=${THREADS:-2}
HGUST=${HGUST:-4..20:2048}
AMP=${AMP:-1..4:4}
W=$(mktemp -d)
cargo build --release --quiet
SW=target/release/sweep
$SW model --tip-mass 0.3 --export "$W/plant.json" >/dev/null
# Gust at t = 0 needs the detection step off (it must come before the gust).
printf '[excitation]\nu_ail_step_deg = 0.0\nt_step_s = 0.0\n' > "$W/no-excitation.toml"
export OMP_NUM_THREADS=$THREADS OPENBLAS_NUM_THREADS=$THREADS MKL_NUM_THREADS=$THREADS
export XLA_FLAGS="--xla_cpu_multi_thread_eigen=true intra_op_parallelism_threads=$THREADS"
for prec in f64 f32; do
  # The engine twice: its default (block-diagonal plant) and --dense (the peers' dense work).
  for real in block-diagonal dense; do
    flag=""; [ $real = dense ] && flag="--dense"
    $SW --model "$W/plant.json" --scenario "$W/no-excitation.toml" --hgust "$HGUST" --amplitude "$AMP" --controller open-loop \
      --t-gust 0 --duration 10 --backend cpu --precision $prec --threads "$THREADS" --quiet $flag --out "$W/engine_${prec}_$real"
    python3 - "$W/engine_${prec}_$real/run.json" $real <<'PYEOF'
import json, sys
i = json.load(open(sys.argv[1]))
print(f"engine {i['precision']} ({sys.argv[2]} plant): {i['n_runs']} runs x {i['steps']} steps in {i['wall_time_s']:.2f} s = {i['scenario_steps_per_s']:.3e} scenario-steps/s, {i['threads']} threads")
PYEOF
  done
  for impl in numpy jax; do
    $PY benches/peers/peers.py --bundle "$W/plant.json" --impl $impl --precision $prec \
      --hgust "$HGUST" --amplitude "$AMP" --engine-csv "$W/engine_${prec}_block-diagonal/scenarios.csv" \
      --engine-run-json "$W/engine_${prec}_block-diagonal/run.json" --engine-run-json "$W/engine_${prec}_dense/run.json"
  done
done
rm -rf "$W"
