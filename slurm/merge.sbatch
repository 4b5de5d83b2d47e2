#!/usr/bin/env bash
# Joins the shards of a Slurm campaign array (slurm/campaign.sbatch) and writes the report.
#
#   sbatch --dependency=afterany:ARRAY_JOB_ID slurm/merge.sbatch OUT_DIR
#
# Merges OUT_DIR/shard-* into OUT_DIR/merged, then `alc report OUT_DIR/merged`. If a shard is
# missing or incomplete, the merge fails naming it (the job ends non-zero): run that task again
# (`sbatch --array=K …`) and this job again. Set ALC_MERGE_PARTIAL=1 to merge what is there
# anyway (the merged directory and its report then say that it is partial).
#SBATCH --job-name=alc-merge
#SBATCH --cpus-per-task=1
#SBATCH --output=alc-merge-%j.out
set -euo pipefail
if [ $# -ne 1 ]; then
    echo "usage: sbatch $0 OUT_DIR" >&2
    exit 2
fi
out=$1
alc=${ALC:-alc}
partial=()
if [ "${ALC_MERGE_PARTIAL:-0}" = 1 ]; then
    partial=(--partial)
fi
shopt -s nullglob
shards=("$out"/shard-*)
if [ ${#shards[@]} -eq 0 ]; then
    echo "no shard directories under '$out'" >&2
    exit 1
fi
"$alc" campaign merge "${shards[@]}" --out "$out/merged" "${partial[@]}"
"$alc" report "$out/merged"
