#!/usr/bin/env bash
# The Slurm path for real (issue 15): a one-node Slurm on localhost (munge + slurmctld + slurmd,
# minimal configuration in a temporary directory), deploy/slurm/submit.sh on a small grid with
# N = 4 shards, a bounded wait for the dependent merge job, and a bit-for-bit comparison of the
# merged results with one unsharded run. Cleans up after itself. Skips (exit 0, one line) only
# where Slurm cannot be installed; everything else that goes wrong fails.
#
# Usage: .ci/slurm-test.sh PATH/TO/sweep
set -euo pipefail
SWEEP="$(realpath "${1:?usage: .ci/slurm-test.sh PATH/TO/sweep}")"
cd "$(dirname "$0")/.."
if ! command -v slurmctld >/dev/null 2>&1; then
  if command -v apt-get >/dev/null 2>&1; then
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
      --no-install-recommends slurm-wlm munge) >/dev/null 2>&1 || true
  fi
fi
if ! command -v slurmctld >/dev/null 2>&1 || ! command -v munged >/dev/null 2>&1; then
  echo "slurm test skipped: slurm-wlm and munge cannot be installed here"
  exit 0
fi
work="$(mktemp -d /tmp/gustsweep-slurm.XXXXXX)"
chmod 755 "$work"
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT
host="$(hostname -s)"
cpus="$(nproc)"
mkdir -p "$work"/{state,spool,munge,log}
# munge with its own socket and key, so a system munged is not disturbed.
dd if=/dev/urandom of="$work/munge/key" bs=1 count=1024 status=none
chmod 400 "$work/munge/key"
munged --force --key-file="$work/munge/key" --socket="$work/munge/sock" \
  --pid-file="$work/munge/pid" --log-file="$work/log/munged.log" --seed-file="$work/munge/seed"
pids+=("$(cat "$work/munge/pid")")
cat > "$work/slurm.conf" <<CONF
ClusterName=gustsweep-ci
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$work/munge/sock
CredType=cred/munge
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldPort=16817
SlurmdPort=16818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
ReturnToService=2
MpiDefault=none
JobCompType=jobcomp/none
JobAcctGatherType=jobacct_gather/none
SlurmctldLogFile=$work/log/slurmctld.log
SlurmdLogFile=$work/log/slurmd.log
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=ci Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$work/slurm.conf"
slurmctld -D -i > "$work/log/ctld.out" 2>&1 & pids+=("$!")
slurmd -D > "$work/log/d.out" 2>&1 & pids+=("$!")
for _ in $(seq 1 60); do
  if sinfo -h -o '%T' 2>/dev/null | grep -qE 'idle|mixed'; then break; fi
  sleep 1
done
if ! sinfo -h -o '%T' 2>/dev/null | grep -qE 'idle|mixed'; then
  echo "slurm test: the one-node cluster did not come up" >&2
  tail -20 "$work"/log/*.log >&2 || true
  exit 1
fi
grid=(--hgust 4..12:6 --cases all --t-gust 3 --duration 4.5 --backend cpu)
"$SWEEP" "${grid[@]}" --quiet --threads 1 --out "$work/whole"
read -r array merge < <(N=4 OUT="$work/out" SWEEP="$SWEEP" CPUS=1 \
  SWEEP_ARGS="${grid[*]}" deploy/slurm/submit.sh)
echo "slurm test: array job $array, merge job $merge"
deadline=$((SECONDS + 600))
while squeue -h -j "$array,$merge" 2>/dev/null | grep -q .; do
  if [ "$SECONDS" -gt "$deadline" ]; then
    echo "slurm test: jobs still queued after 600 s" >&2
    squeue >&2 || true
    exit 1
  fi
  sleep 2
done
for f in scenarios.csv envelope.csv; do
  if ! cmp -s "$work/whole/$f" "$work/out/merged/$f"; then
    echo "slurm test: merged $f differs from the unsharded run" >&2
    cat "$work/out"/*.log >&2 || true
    exit 1
  fi
done
"$SWEEP" merge --check "$work/out"/shard-*/ >/dev/null
echo "slurm test: 4 shards through Slurm merged bit-identical to the unsharded run"
