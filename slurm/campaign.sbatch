#!/usr/bin/env bash
# One shard of an ALC campaign per Slurm array task (README, "Campaigns on a cluster").
#
#   sbatch --array=1-N slurm/campaign.sbatch PROFILE OUT_DIR
#
# Task `i` of the array runs shard `i/N` (`alc campaign --shard slurm` reads SLURM_ARRAY_TASK_ID,
# _COUNT and _MIN) into OUT_DIR/shard-<task id>, with as many worker threads as the task has
# CPUs. A task that is killed resumes where it stopped when it runs again (`scontrol requeue`).
# `slurm/merge.sbatch` joins the shards; `slurm/submit.sh` submits both. The `alc` binary is
# `$ALC` if set, else `alc` on the PATH (`cargo install --path .`).
#SBATCH --job-name=alc-campaign
#SBATCH --cpus-per-task=1
#SBATCH --output=alc-campaign-%A_%a.out
set -euo pipefail
if [ $# -ne 2 ]; then
    echo "usage: sbatch --array=1-N $0 PROFILE OUT_DIR" >&2
    exit 2
fi
profile=$1
out=$2
exec "${ALC:-alc}" campaign "$profile" \
    --out "$out/shard-${SLURM_ARRAY_TASK_ID:?not in a Slurm array task}" \
    --shard slurm --threads "${SLURM_CPUS_PER_TASK:-1}" --no-report
