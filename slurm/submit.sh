#!/usr/bin/env bash
# Submits an ALC campaign to Slurm as an array of N shards and a merge that runs after them.
#
#   slurm/submit.sh PROFILE OUT_DIR N [extra sbatch options…]
#
# Prints the two job ids (array, merge). The merged campaign and its report end up in
# OUT_DIR/merged. Extra options (e.g. --partition=short --time=01:00:00) go to both jobs.
set -euo pipefail
if [ $# -lt 3 ]; then
    echo "usage: $0 PROFILE OUT_DIR N [sbatch options...]" >&2
    exit 2
fi
here=$(cd "$(dirname "$0")" && pwd)
profile=$1
out=$2
n=$3
shift 3
mkdir -p "$out"
array=$(sbatch --parsable "$@" --array="1-$n" --output="$out/campaign-%A_%a.out" \
    "$here/campaign.sbatch" "$profile" "$out")
array=${array%%;*}
merge=$(sbatch --parsable "$@" --dependency="afterany:$array" --output="$out/merge-%j.out" \
    "$here/merge.sbatch" "$out")
merge=${merge%%;*}
echo "$array $merge"
