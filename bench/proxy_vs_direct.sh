#!/usr/bin/env bash
# Side by side in one run: the same three replicas (build/bin/mambabev-server, small preset, one
# thread each) addressed directly and through HAProxy running deploy/haproxy/haproxy.cfg (its
# addresses rewritten for loopback, as tests/replica_set.h does), with mambabev-loadgen.
#   1 session:  direct to replica 0, then through the proxy, alternating, ROUNDS times each.
#   8 sessions: through the proxy (the hash spreads them), then directly with the same number of
#               sessions per replica the proxy gave (one loadgen per replica at once; their
#               throughput is all results over the longest run's wall time, their latency the
#               highest of the three percentiles).
# Prints every loadgen report (JSON), then one {"bench": "proxy_vs_direct", ...} line per case
# with the medians over the rounds and the ratio proxy / direct (> 1: the proxy costs).
#   bench/proxy_vs_direct.sh [ROUNDS=3] [FRAMES=40]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-3}
frames=${2:-40}
work=$(mktemp -d)
pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill -9 "$pid" 2>/dev/null || true; done
  rm -rf "$work"
}
trap cleanup EXIT

free_port() { /usr/bin/python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }

grpc=() metrics=()
for i in 0 1 2; do
  grpc[$i]=$(free_port)
  metrics[$i]=$(free_port)
  build/bin/mambabev-server --listen=127.0.0.1:${grpc[$i]} --metrics_listen=127.0.0.1:${metrics[$i]} \
    --preset=small --threads=1 --preprocess_threads=1 --max_session_fps=0 --server_id=replica$i \
    2>"$work/replica$i.log" &
  pids+=($!)
done
proxy=$(free_port)
/usr/bin/python3 - "$work/haproxy.cfg" "$proxy" "${grpc[*]}" "${metrics[*]}" <<'PY'
import sys
out, proxy, grpc, metrics = sys.argv[1], sys.argv[2], sys.argv[3].split(), sys.argv[4].split()
lines = []
for line in open("deploy/haproxy/haproxy.cfg"):
    words = line.split()
    if line.strip().startswith("bind :8080 proto h2"):
        lines.append(f"    bind 127.0.0.1:{proxy} proto h2\n")
    elif words and words[0] == "server-template":
        options, skip = [], False
        for w in words[4:]:
            if skip:
                skip = False
            elif w in ("resolvers", "init-addr", "port"):
                skip = True
            else:
                options.append(w)
        for i, (g, m) in enumerate(zip(grpc, metrics)):
            lines.append(f"    server replica{i} 127.0.0.1:{g} {' '.join(options)} port {m}\n")
    else:
        lines.append(line)
open(out, "w").writelines(lines)
PY
haproxy -db -f "$work/haproxy.cfg" >"$work/haproxy.log" 2>&1 &
pids+=($!)
for i in 0 1 2; do
  until [ "$(curl -s --max-time 1 127.0.0.1:${metrics[$i]}/ready)" = "SERVING" ]; do sleep 0.5; done
done
sleep 3  # HAProxy's health checks (inter 1s, rise 1) put every replica in

loadgen() {  # TARGET SESSIONS NAME -> one JSON report, tagged, appended to the results
  build/bin/mambabev-loadgen --server="$1" --sessions="$2" --frames="$frames" --json |
    /usr/bin/python3 -c 'import json,sys; r=json.loads(sys.stdin.readline()); r["case"]=sys.argv[1]; print(json.dumps(r))' "$3" |
    tee -a "$work/results.jsonl"
}

for round in $(seq "$rounds"); do
  loadgen 127.0.0.1:${grpc[0]} 1 direct_1
  loadgen 127.0.0.1:$proxy 1 proxy_1
done
# Where the proxy puts 8 sessions: the replicas' own session counters across one run through it.
started() { curl -s 127.0.0.1:${metrics[$1]}/metrics | awk '/^mambabev_sessions_started_total /{printf "%d", $2}'; }
before=() share=()
for i in 0 1 2; do before[$i]=$(started $i); done
loadgen 127.0.0.1:$proxy 8 proxy_8
for i in 0 1 2; do share[$i]=$(( $(started $i) - ${before[$i]} )); done
for round in $(seq "$rounds"); do
  [ "$round" -gt 1 ] && loadgen 127.0.0.1:$proxy 8 proxy_8
  direct=()
  for i in 0 1 2; do
    if [ "${share[$i]}" -gt 0 ]; then
      loadgen 127.0.0.1:${grpc[$i]} "${share[$i]}" "direct_8_replica$i" > "$work/direct$i.json" &
      direct+=($!)
    fi
  done
  wait "${direct[@]}"
  cat "$work"/direct*.json | /usr/bin/python3 -c '
import json, sys
runs = [json.loads(l) for l in sys.stdin if l.strip()]
print(json.dumps({"case": "direct_8", "sessions": sum(r["sessions"] for r in runs),
                  "results": sum(r["results"] for r in runs),
                  "wall_s": max(r["wall_s"] for r in runs),
                  "throughput_fps": sum(r["results"] for r in runs) / max(r["wall_s"] for r in runs),
                  "latency_ms": {"p50": max(r["latency_ms"]["p50"] for r in runs),
                                 "p99": max(r["latency_ms"]["p99"] for r in runs)}}))' |
    tee -a "$work/results.jsonl"
  rm -f "$work"/direct*.json
done
/usr/bin/python3 - "$work/results.jsonl" "${share[*]}" <<'PY'
import json, statistics, sys
runs = [json.loads(l) for l in open(sys.argv[1]) if l.startswith("{")]
def median(case, key, sub=None):
    values = [r[key][sub] if sub else r[key] for r in runs if r["case"] == case]
    return statistics.median(values)
for n in (1, 8):
    d, p = f"direct_{n}", f"proxy_{n}"
    out = {"bench": "proxy_vs_direct", "sessions": n,
           "sessions_per_replica": sys.argv[2] if n == 8 else "1 0 0",
           "direct_p50_ms": median(d, "latency_ms", "p50"), "proxy_p50_ms": median(p, "latency_ms", "p50"),
           "direct_p99_ms": median(d, "latency_ms", "p99"), "proxy_p99_ms": median(p, "latency_ms", "p99"),
           "direct_fps": median(d, "throughput_fps"), "proxy_fps": median(p, "throughput_fps")}
    out["p50_ratio"] = round(out["proxy_p50_ms"] / out["direct_p50_ms"], 3)
    out["fps_ratio"] = round(out["proxy_fps"] / out["direct_fps"], 3)
    print(json.dumps(out))
PY
