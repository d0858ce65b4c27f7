#!/usr/bin/env bash
# The README's main-job command: installs the dependencies, builds, starts panoloc-server on the
# simulated laboratory with an embedded SQLite file, drives the C-shaped path of the thesis
# (7.2.2) in MAPPING mode, streams every pose to the CLI, and prints the final error against the
# ground truth next to odometry's. Then shows the map that was stored and stops the server.
#
# Environment: PANOLOC_BUILD_DIR (default build), PANOLOC_DEMO_DIR (default $build/demo),
# PANOLOC_DEMO_PORT (default 50051), PANOLOC_DEMO_SCENARIO (default lab_c_drive),
# PANOLOC_DEMO_MODE (default mapping), PANOLOC_DEMO_REAL_TIME (1: scans at the drive's own pace,
# about 75 s; default 0: as fast as they are processed).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh

build_dir=${PANOLOC_BUILD_DIR:-build}
demo_dir=${PANOLOC_DEMO_DIR:-$build_dir/demo}
port=${PANOLOC_DEMO_PORT:-50051}
scenario=${PANOLOC_DEMO_SCENARIO:-lab_c_drive}
mode=${PANOLOC_DEMO_MODE:-mapping}
real_time=false
if [[ "${PANOLOC_DEMO_REAL_TIME:-0}" == 1 ]]; then real_time=true; fi
server="127.0.0.1:$port"
rm -rf "$demo_dir"
mkdir -p "$demo_dir"

map_args=()
if [[ "$mode" == mapping ]]; then map_args=(--map lab); fi
"$build_dir/server/panoloc-server" --listen "$server" --db "$demo_dir/panoloc.db" \
  --scanner "sim:$scenario" --real_time="$real_time" --mode "$mode" "${map_args[@]}" \
  --start_delay 3 \
  >"$demo_dir/server.log" 2>&1 &
server_pid=$!
trap 'kill "$server_pid" 2>/dev/null || true' EXIT

# Wait until the server listens (it holds the scanner back for --start_delay seconds, so that the
# CLI below subscribes before the first scan).
for _ in $(seq 1 100); do
  if grep -q "scanner starts in" "$demo_dir/server.log"; then break; fi
  if ! kill -0 "$server_pid" 2>/dev/null; then
    cat "$demo_dir/server.log" >&2
    echo "run.sh: panoloc-server exited" >&2
    exit 1
  fi
  sleep 0.1
done

echo "== panoloc-server on sim:$scenario ($mode), database $demo_dir/panoloc.db =="
# The stream ends when the simulated drive has ended.
"$build_dir/client/panoloc" poses --server "$server" --queue 1024 --compare \
  --tum "$demo_dir/poses.tum" --jsonl "$demo_dir/poses.jsonl"

echo
echo "== the map stored in SQLite =="
"$build_dir/client/panoloc" map ls --server "$server"
"$build_dir/client/panoloc" status --server "$server" | head -n 20

kill -TERM "$server_pid"
wait "$server_pid" || true
trap - EXIT
echo
echo "poses: $demo_dir/poses.tum (TUM), $demo_dir/poses.jsonl (JSON lines); server log: \
$demo_dir/server.log"
