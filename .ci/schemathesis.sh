#!/usr/bin/env bash
# The HTTP API fuzzed from its own OpenAPI document (schemathesis) against a running
# `rigd serve` on the simulated rig: every generated request gets a documented answer, never
# a 5xx, and every answer matches its schema. Bounded: EXAMPLES per operation (default 10).
#
#   .ci/schemathesis.sh [RIGD] [SCHEMATHESIS]     (defaults: target/debug/rigd, schemathesis)
#
# Not checked: `positive_data_acceptance`, that a request valid by the schema is accepted.
# The API checks more than a schema can say (a unit quaternion, light files that parse, an
# opaque cursor, LEDs this rig has) and answers those 400/422 by design.
set -euo pipefail
rigd=${1:-target/debug/rigd}
st=${2:-schemathesis}
examples=${EXAMPLES:-10}
data=$(mktemp -d)
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
log="$data/rigd.log"
"$rigd" serve --data "$data/captures" --listen "127.0.0.1:$port" --robot-listen off >"$log" 2>&1 &
pid=$!
trap 'kill "$pid" 2>/dev/null || true; rm -rf "$data"' EXIT
for _ in $(seq 100); do
  python3 -c "import urllib.request as u; u.urlopen('http://127.0.0.1:$port/readyz', timeout=2)" \
    2>/dev/null && break
  kill -0 "$pid" 2>/dev/null || { cat "$log"; echo "rigd serve did not start" >&2; exit 1; }
  sleep 0.2
done
rc=0
"$st" run "http://127.0.0.1:$port/v1/openapi.json" --url "http://127.0.0.1:$port" \
  --max-examples "$examples" --checks all --exclude-checks positive_data_acceptance \
  --request-timeout 10 --no-color --seed 1 || rc=$?
kill -TERM "$pid"
wait "$pid" || { echo "rigd serve exited with $? after SIGTERM" >&2; rc=1; }
# The daemon's own view: nothing it answered was an internal error, and every LED is off.
if grep -q 'code="internal"' "$log"; then
  grep 'code="internal"' "$log" | head -5 >&2
  echo "rigd logged internal errors" >&2
  rc=1
fi
grep -q "every LED is off" "$log" || { tail -20 "$log" >&2; echo "rigd did not report every LED off" >&2; rc=1; }
exit "$rc"
