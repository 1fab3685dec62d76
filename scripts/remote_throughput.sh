#!/usr/bin/env bash
# Rollout throughput of 2 remote workers over loopback against 2 local workers, on
# configs/car_sd_meta.toml with bigger batches (at batch 1000 rollouts are a small
# part of each iteration). Prints env steps per rollout-second for both, and the
# per-iteration rollout time difference (weight broadcast + batch transfer).
# Usage: scripts/remote_throughput.sh [BATCH] [ITERATIONS]
# Env: WORKERS (2), WORKER_ARGS (e.g. "--threads 2"), LEARNER_WRAPPER and
#      WORKER_WRAPPER (a command to run them under, e.g. /usr/bin/time), KEEP=1 keeps
#      the run directories.
set -euo pipefail
cd "$(dirname "$0")/.."
batch=${1:-20000}
iterations=${2:-10}
cargo build --release -q
bin=target/release
out=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; [ -n "${KEEP:-}" ] || rm -rf "$out"' EXIT
echo "runs in $out"
make_config() { # name local_workers
  sed -e "s/^batch_size = .*/batch_size = $batch/" -e "s/^iterations = .*/iterations = $iterations/" \
    -e "s/^local_workers = .*//" configs/car_sd_meta.toml > "$out/$1.toml"
  python3 - "$out/$1.toml" "$2" "$out/$1" <<'PY'
import sys, re
path, workers, run = sys.argv[1], sys.argv[2], sys.argv[3]
text = open(path).read()
text = text.replace("[train]\n", f"[train]\nlocal_workers = {workers}\n", 1)
text += f'\n[run]\ndir = "{run}"\nbasis_cache = "runs/basis-cache"\n' if "[run]" not in text else ""
open(path, "w").write(text)
PY
}
workers=${WORKERS:-2}
make_config local "$workers"
make_config remote 0
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
printf '\n[service]\nlisten = "127.0.0.1:%s"\nmin_workers = %s\n' "$port" "$workers" >> "$out/remote.toml"
RUST_LOG=warn ${LEARNER_WRAPPER:-} "$bin/learner" --config "$out/local.toml" > /dev/null
RUST_LOG=warn ${LEARNER_WRAPPER:-} "$bin/learner" --config "$out/remote.toml" > /dev/null &
learner=$!
for i in $(seq "$workers"); do RUST_LOG=warn ${WORKER_WRAPPER:-} "$bin/worker" --connect "http://127.0.0.1:$port" --once --name "w$i" ${WORKER_ARGS:-} & done
wait $learner
python3 - "$out" "$iterations" <<'PY'
import json, sys
out, iterations = sys.argv[1], int(sys.argv[2])
r = {k: json.load(open(f"{out}/{k}/summary.json")) for k in ("local", "remote")}
for k, s in r.items():
    print(f"{k:6}: {s['env_steps']} steps, rollouts {s['rollout_seconds']:.3f} s "
          f"({s['env_steps'] / s['rollout_seconds']:,.0f} steps/s), updates {s['update_seconds']:.3f} s, "
          f"whole {s['seconds']:.3f} s ({s['env_steps'] / s['seconds']:,.0f} steps/s)")
l, m = r["local"], r["remote"]
print(f"remote/local rollout throughput: {(m['env_steps']/m['rollout_seconds'])/(l['env_steps']/l['rollout_seconds']):.1%}")
print(f"remote/local whole-run throughput: {(m['env_steps']/m['seconds'])/(l['env_steps']/l['seconds']):.1%}")
print(f"extra rollout time per iteration: {(m['rollout_seconds']-l['rollout_seconds'])/iterations*1000:.1f} ms")
PY
