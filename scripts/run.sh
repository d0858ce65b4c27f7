#!/usr/bin/env bash
# The README's main-job command: installs the dependencies, builds, and extracts the line
# segments of real laser scans. Reads the full Radish Intel log from the data directory
# ($PANOLOC_DATA_DIR, default ../shared/data) when it is there, else the excerpt in tests/data.
# Extra arguments go to panoloc-extract (e.g. --scan=100 --count=3).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
data_dir=${PANOLOC_DATA_DIR:-../shared/data}
log=tests/data/intel-excerpt.log.gz
if [[ -f "$data_dir/radish/intel-corrected.log.gz" ]]; then
  log="$data_dir/radish/intel-corrected.log.gz"
fi
exec "${PANOLOC_BUILD_DIR:-build}/server/panoloc-extract" --log="$log" "$@"
