#!/usr/bin/env bash
# The OpenAPI document against schemathesis (property-based requests made
# from it: coverage, fuzzing and stateful phases, every check), once with
# the submit token and once with the worker token, on a fresh server that
# holds one smoke study. A documented bench, not a CI test (it needs
# `pip install schemathesis` and takes about a minute).
#
#   tools/hostile/schemathesis.sh target/release/pdwlab 8811
#
# `positive_data_acceptance` is left out for every operation: five bodies
# carry content whose rules are not JSON Schema's to state (a study file as
# the definition, a condition of that study, a training-log row and an
# episode record of locomotion's types, a safetensors checkpoint), and the
# server refuses such bodies with a 422 naming the field, as documented.
# With it included, exactly those five are what it reports.
set -euo pipefail
bin=${1:?the pdwlab binary}
port=${2:-8811}
dir=$(mktemp -d)
"$bin" serve --data "$dir/data" --bind "127.0.0.1:$port" > "$dir/serve.log" 2>&1 &
server=$!
trap 'kill $server 2>/dev/null || true; rm -rf "$dir"' EXIT
for _ in $(seq 50); do
    curl -sf "http://127.0.0.1:$port/api/health" > /dev/null && break
    sleep 0.2
done
repo=$(cd "$(dirname "$0")/../.." && pwd)
bin=$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")
"$bin" submit "$repo/experiments/forward.toml" --scale smoke --conditions flat \
    --seeds 1 --server "http://127.0.0.1:$port" --data "$dir/data" > /dev/null
status=0
# schemathesis keeps a cache in its working directory: the scratch one.
cd "$dir"
for who in submit worker; do
    echo "== with the $who token"
    schemathesis run "http://127.0.0.1:$port/api/openapi.json" \
        -H "Authorization: Bearer $(cat "$dir/data/tokens/$who")" \
        --checks all --exclude-checks positive_data_acceptance \
        --max-examples 50 --workers 2 || status=1
done
exit $status
