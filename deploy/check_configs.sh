#!/usr/bin/env bash
# Checks every configuration file under deploy/; exits non-zero on the first failure.
#   promtool check config   prometheus/prometheus.yml (and the rule files it names)
#   promtool check rules    prometheus/alerts.yml
#   promtool test rules     prometheus/alerts_test.yml (each alert fires on its input, none on a
#                           healthy replica)
#   yamllint (strict)       every YAML file under deploy/, with deploy/.yamllint
#   json.tool               grafana/mambabev-dashboard.json
#   haproxy -c              haproxy/haproxy.cfg (tests/replica_set_test.cpp runs it)
#   check_manifests.py      the structural properties of the Kubernetes, Envoy, Prometheus and
#                           adapter configs (probes, drain timing, non-root, GPU request, session
#                           hashing, autoscaling metric, metric names, each Deployment's session
#                           capacity from its own flags); then promtool parses the dashboard's
#                           queries
# Usage: check_configs.sh MAMBABEV_SERVER_BINARY (it computes the Deployments' capacities).
# Tools: promtool (Debian package prometheus), yamllint, /usr/bin/python3 with python3-yaml.
# CTest runs this script as the test deploy_check_configs.
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
python=/usr/bin/python3
server="${1:?usage: check_configs.sh MAMBABEV_SERVER_BINARY}"

fail() { echo "check_configs: $*" >&2; exit 1; }
step() { echo; echo "== $*"; }

command -v promtool >/dev/null 2>&1 || fail "promtool not found (Debian package prometheus)"
command -v yamllint >/dev/null 2>&1 || fail "yamllint not found (Debian package yamllint)"
command -v haproxy >/dev/null 2>&1 || fail "haproxy not found (Debian package haproxy)"
[ -x "$python" ] || fail "$python not found"
"$python" -c 'import yaml' 2>/dev/null || fail "$python cannot import yaml (package python3-yaml)"

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

step "promtool check config prometheus/prometheus.yml"
# Debian's Prometheus is built without Kubernetes service discovery, so its promtool rejects
# kubernetes_sd_configs. Probe for it; without it, check a copy whose kubernetes_sd_configs are
# replaced by file_sd_configs: everything else, relabelling included, is checked the same way,
# and check_manifests.py checks the discovery block itself.
printf 'scrape_configs:\n  - job_name: probe\n    kubernetes_sd_configs:\n      - role: pod\n' \
  > "$tmp/probe.yml"
if promtool check config "$tmp/probe.yml" >/dev/null 2>&1; then
  promtool check config "$here/prometheus/prometheus.yml"
else
  echo "promtool has no Kubernetes service discovery: checking with kubernetes_sd_configs" \
       "replaced by file_sd_configs"
  mkdir "$tmp/prometheus"
  cp "$here/prometheus/alerts.yml" "$tmp/prometheus/"
  echo '[]' > "$tmp/prometheus/targets.json"
  "$python" - "$here/prometheus/prometheus.yml" "$tmp/prometheus" <<'PY'
import sys, yaml
src, out = sys.argv[1], sys.argv[2]
cfg = yaml.safe_load(open(src))
replaced = 0
for job in cfg.get("scrape_configs", []):
    if job.pop("kubernetes_sd_configs", None) is not None:
        job["file_sd_configs"] = [{"files": [out + "/targets.json"]}]
        replaced += 1
if not replaced:
    sys.exit("no kubernetes_sd_configs to replace")
yaml.safe_dump(cfg, open(out + "/prometheus.yml", "w"))
PY
  promtool check config "$tmp/prometheus/prometheus.yml"
fi

step "promtool check rules prometheus/alerts.yml"
promtool check rules "$here/prometheus/alerts.yml"

step "promtool test rules prometheus/alerts_test.yml"
promtool test rules "$here/prometheus/alerts_test.yml"

step "yamllint --strict (deploy/.yamllint)"
mapfile -t yaml_files < <(find "$here" -type f \( -name '*.yaml' -o -name '*.yml' \) | sort)
[ ${#yaml_files[@]} -gt 0 ] || fail "no YAML files under $here"
yamllint --strict -c "$here/.yamllint" "${yaml_files[@]}"
printf '  %s\n' "${yaml_files[@]#"$here"/}"

step "JSON: grafana/mambabev-dashboard.json"
"$python" -m json.tool "$here/grafana/mambabev-dashboard.json" >/dev/null
echo "  valid JSON"

step "haproxy -c haproxy/haproxy.cfg"
haproxy -c -f "$here/haproxy/haproxy.cfg"

step "check_manifests.py"
"$python" "$here/check_manifests.py" --server "$server" --dashboard-rules "$tmp/dashboard_rules.yml"

step "promtool check rules: the dashboard's queries"
promtool check rules "$tmp/dashboard_rules.yml"

echo
echo "check_configs: all checks passed"
