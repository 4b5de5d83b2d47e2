#!/usr/bin/env bash
# The Slurm drill (issue 17 item 3): installs Slurm and MUNGE from Debian's packages if they are
# missing, starts a single-node cluster on this machine (slurmctld and one slurmd, with a
# slurm.conf and a MUNGE key of its own in a temporary directory), submits the quick campaign as
# a 4-task array with slurm/submit.sh, waits for it and its merge job, and checks that the
# merged runs.csv equals a single-machine run of the same campaign byte for byte (both in the
# canonical order a merge writes). Also checks that `--shard slurm` outside Slurm is refused.
#
#   tests/slurm/run.sh            # uses ./target/release/alc, building it if needed
#   ALC=/path/to/alc tests/slurm/run.sh
#
# Container notes (what works without systemd and cgroups, as root): proctrack/linuxproc,
# task/none, no accounting, no cgroup.conf; munged is started by hand with --force on its own
# key and socket; the daemons run in the foreground (-D) as children of this script, which stops
# them (by their process ids) on exit. Ports 16817/16818 unless SLURM_TEST_PORT is set.
set -euo pipefail
cd "$(dirname "$0")/../.."
repo=$(pwd)
t0=$(date +%s)
say() { echo "slurm-test [$(($(date +%s) - t0)) s]: $*"; }

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    say "installing slurm-wlm and munge"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
fi
if [ -z "${ALC:-}" ]; then
    cargo build --release --locked --quiet --bin alc
    ALC=$repo/target/release/alc
fi
export ALC

tmp=$(mktemp -d /tmp/alc-slurm.XXXXXX)
pids=()
cleanup() {
    local rc=$?
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
    if [ $rc -eq 0 ]; then
        rm -rf "$tmp"
    else
        echo "slurm-test: failed; logs kept in $tmp" >&2
        tail -n 20 "$tmp"/*.log "$tmp"/camp/*.out 2>/dev/null >&2 || true
    fi
}
trap cleanup EXIT

# MUNGE: a key and a socket of this test's own.
dd if=/dev/urandom of="$tmp/munge.key" bs=1024 count=1 status=none
chmod 400 "$tmp/munge.key"
munged --foreground --force --key-file="$tmp/munge.key" --socket="$tmp/munge.sock" \
    --pid-file="$tmp/munged.pid" --log-file="$tmp/munged.log" --seed-file="$tmp/munged.seed" \
    2>>"$tmp/munged.log" &
pids+=($!)

host=$(hostname -s)
cpus=$(nproc)
port=${SLURM_TEST_PORT:-16817}
mkdir -p "$tmp/state" "$tmp/spool"
cat >"$tmp/slurm.conf" <<CONF
ClusterName=alctest
SlurmctldHost=$host
SlurmctldPort=$port
SlurmdPort=$((port + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$tmp/munge.sock
CredType=cred/munge
StateSaveLocation=$tmp/state
SlurmdSpoolDir=$tmp/spool
SlurmctldPidFile=$tmp/slurmctld.pid
SlurmdPidFile=$tmp/slurmd.pid
SlurmctldLogFile=$tmp/slurmctld.log
SlurmdLogFile=$tmp/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
MinJobAge=600
NodeName=$host CPUs=$cpus State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF=$tmp/slurm.conf
for _ in $(seq 50); do [ -S "$tmp/munge.sock" ] && break; sleep 0.1; done
slurmctld -D -f "$SLURM_CONF" 2>>"$tmp/slurmctld.log" &
pids+=($!)
slurmd -D -N "$host" -f "$SLURM_CONF" 2>>"$tmp/slurmd.log" &
pids+=($!)
for i in $(seq 120); do
    state=$(sinfo -h -n "$host" -o %T 2>/dev/null || true)
    [ "$state" = idle ] && break
    [ "$i" = 120 ] && { echo "slurm-test: the node did not come up (state '$state')" >&2; exit 1; }
    sleep 0.5
done
say "cluster up: $(sinfo -h -o '%P %D %T %c')"

# Outside a Slurm array task, --shard slurm is refused with the variable's name (exit 2).
set +e
msg=$(env -u SLURM_ARRAY_TASK_ID "$ALC" campaign quick --out "$tmp/none" --shard slurm 2>&1)
rc=$?
set -e
if [ $rc -ne 2 ] || [[ $msg != *"SLURM_ARRAY_TASK_ID is not set"* ]]; then
    echo "slurm-test: --shard slurm outside slurm gave rc $rc: $msg" >&2
    exit 1
fi

read -r array merge < <(slurm/submit.sh "$repo/profiles/campaigns/quick.toml" "$tmp/camp" 4)
say "submitted array job $array (4 tasks) and merge job $merge"
deadline=$(($(date +%s) + ${SLURM_TEST_TIMEOUT_S:-900}))
while [ -n "$(squeue -h -j "$array,$merge" -o %i 2>/dev/null)" ]; do
    if [ "$(date +%s)" -gt "$deadline" ]; then
        echo "slurm-test: jobs still queued or running after the timeout" >&2
        squeue >&2
        exit 1
    fi
    sleep 1
done
states=$(for j in "$array" "$merge"; do scontrol show job "$j"; done | grep -o 'JobState=[A-Z_]*')
say "job states: $(sort <<<"$states" | uniq -c | paste -sd' ')"
if grep -qv 'JobState=COMPLETED' <<<"$states"; then
    echo "slurm-test: a job did not complete" >&2
    exit 1
fi
[ -f "$tmp/camp/merged/runs.csv" ] || { echo "slurm-test: the merge wrote no runs.csv" >&2; exit 1; }
say "$(cat "$tmp"/camp/merge-*.out | grep '^merged')"

# The same campaign on this machine, in the canonical order a merge writes.
"$ALC" campaign quick --out "$tmp/single" --threads "$cpus" --no-report >/dev/null 2>&1
"$ALC" campaign merge "$tmp/single" --out "$tmp/single-canonical" >/dev/null
cmp "$tmp/single-canonical/runs.csv" "$tmp/camp/merged/runs.csv"
rows=$(($(wc -l <"$tmp/camp/merged/runs.csv") - 1))
say "ok: the merged 4-task array's $rows rows equal a single-machine run byte for byte"
