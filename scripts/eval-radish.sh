#!/usr/bin/env bash
# Runs `panoloc-eval pairs` on every Radish log, without a guess (--odometry zero) and with the
# chained raw odometry (--odometry raw), and prints a markdown table. From the repository root:
#   bash scripts/eval-radish.sh
# Environment:
#   PANOLOC_DATA_DIR   data directory holding radish/ (default: ../shared/data)
#   PANOLOC_BUILD_DIR  build directory holding tools/panoloc-eval (default: build)
#   PANOLOC_EVAL_ARGS  more arguments for every run, e.g. "--mode best-match --max_scans 500"
# Each cell is "10 cm / 3 deg (5 cm / 2 deg)" success over consecutive keyframe pairs; LOST counts
# scans, confident-wrong counts pairs (later scan COMPLETE, not ambiguous, > 30 cm or > 5 deg);
# both as "no guess / raw odometry". The last two columns come from the raw odometry run: the
# pairs whose reference the laser contradicts (tools/eval_pairs.h, AuditReference) and the
# success on all the other pairs.
set -euo pipefail
cd "$(dirname "$0")/.."
data_dir="${PANOLOC_DATA_DIR:-../shared/data}/radish"
eval_bin="${PANOLOC_BUILD_DIR:-build}/tools/panoloc-eval"
read -r -a extra_args <<< "${PANOLOC_EVAL_ARGS:-}"

if [[ ! -x "$eval_bin" ]]; then
  echo "eval-radish: $eval_bin not found; build it first (target panoloc-eval)" >&2
  exit 2
fi
shopt -s nullglob
logs=("$data_dir"/*.log "$data_dir"/*.log.gz)
if [[ ${#logs[@]} -eq 0 ]]; then
  echo "eval-radish: no *.log or *.log.gz under $data_dir (set PANOLOC_DATA_DIR)" >&2
  exit 2
fi

# The value of a key of panoloc-eval's flat JSON object.
field() { sed -n "s/.*\"$2\": \([^,}]*\).*/\1/p" <<< "$1" | tr -d '"'; }
cell() {
  printf '%.1f %% (%.1f %%)' "$(field "$1" "$2_pct_10cm_3deg")" "$(field "$1" "$2_pct_5cm_2deg")"
}

printf '| log | pairs | odometry alone | no guess 10cm/3deg (5cm/2deg) '
printf '| raw odometry 10cm/3deg (5cm/2deg) | LOST | confident-wrong '
printf '| reference contradicted | raw odometry, the other pairs |\n'
echo "|---|---|---|---|---|---|---|---|---|"
for log in "${logs[@]}"; do
  name=$(basename "$log")
  name=${name%.gz}
  name=${name%.log}
  zero=$("$eval_bin" pairs "$log" --odometry zero --json "${extra_args[@]}")
  raw=$("$eval_bin" pairs "$log" --odometry raw --json "${extra_args[@]}")
  if [[ $(field "$zero" has_odometry) == true ]]; then
    odometry=$(cell "$zero" odometry)
  else
    odometry="no ODOM"
  fi
  printf '| %s | %s | %s | %s | %s | %s / %s | %s / %s | %s | %s |\n' "$name" \
    "$(field "$zero" pairs)" "$odometry" "$(cell "$zero" engine)" "$(cell "$raw" engine)" \
    "$(field "$zero" LOST)" "$(field "$raw" LOST)" \
    "$(field "$zero" confident_wrong)" "$(field "$raw" confident_wrong)" \
    "$(field "$raw" reference_contradicted)" "$(cell "$raw" uncontradicted)"
done
