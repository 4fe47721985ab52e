#!/usr/bin/python3
"""Structural checks of the deployment configuration under deploy/.

Asserts the properties the replica set depends on, which schema checks cannot see:
  - each Deployment (deploy/kubernetes/cpu, deploy/kubernetes/gpu) probes gRPC health on the port
    the server listens on, gives preStop plus --shutdown_grace_ms time to finish before the
    kubelet kills it, runs as a non-root user on a read-only root filesystem, sets resources, and
    (GPU variant) requests nvidia.com/gpu with --device=cuda;
  - the headless Service selects those pods and exposes that port;
  - the HorizontalPodAutoscaler scales that Deployment on the pods metric mambabev_queue_depth,
    which the prometheus-adapter rule publishes from the namespace and pod labels that the
    Prometheus Kubernetes job attaches;
  - Envoy hashes every route on x-session-id into a RING_HASH or MAGLEV cluster that resolves the
    headless Service with STRICT_DNS, speaks HTTP/2 upstream and checks gRPC health;
  - every mambabev_* metric named by the alerts, the dashboard, the autoscaler and the adapter is
    one the server exports (server/metrics/*.cpp);
  - each Deployment's session flags hold what they promise: mambabev-server --print_capacity, run
    with the Deployment's own args (weights are not read), reports a session capacity equal to
    --max_sessions, i.e. --max_state_bytes holds --max_sessions of the preset's BEV maps;
  - the optional state tier (kubernetes/state-tier, a kustomize Component) patches that
    Deployment with --session_state_redis naming its Redis Service and port, the server accepts
    the patched args, and its Redis persists nothing, bounds its memory, evicts by TTL and runs
    as non-root;
  - the HAProxy Kubernetes objects (deploy/haproxy) load haproxy.cfg from their ConfigMap where
    haproxy reads it, listen where haproxy.cfg binds, and haproxy.cfg resolves the headless
    Service's gRPC port and checks /ready on its metrics port;
  - every dashboard panel has queries. With --dashboard-rules FILE, the dashboard's queries are
    written as a Prometheus rules file so that promtool can parse them.

Prints one line per check; exits 1 when any fails.
"""

import argparse
import glob
import json
import os
import re
import subprocess
import sys

import yaml

HERE = os.path.dirname(os.path.abspath(__file__))


class Checker:
    def __init__(self):
        self.failures = 0

    def check(self, ok, what):
        print(("ok    " if ok else "FAIL  ") + what)
        if not ok:
            self.failures += 1
        return ok


def load_yaml(path):
    with open(path) as f:
        return [d for d in yaml.safe_load_all(f) if d is not None]


def kustomize_objects(c, directory, seen=None):
    """The objects a kustomization's resources list (files and nested kustomizations)."""
    seen = seen if seen is not None else set()
    directory = os.path.normpath(directory)
    if directory in seen:
        return []
    seen.add(directory)
    kfile = os.path.join(directory, "kustomization.yaml")
    if not c.check(os.path.isfile(kfile), f"{rel(kfile)} exists"):
        return []
    objects = []
    for entry in load_yaml(kfile)[0].get("resources", []):
        path = os.path.join(directory, entry)
        if os.path.isdir(path):
            objects += kustomize_objects(c, path, seen)
        elif c.check(os.path.isfile(path), f"{rel(kfile)}: resource {entry} exists"):
            objects += [(path, o) for o in load_yaml(path)]
    return objects


def rel(path):
    return os.path.relpath(path, os.path.dirname(HERE))


def flag(args, name):
    """Value of --name=VALUE in a container's args, or None."""
    for a in args:
        if a.startswith(f"--{name}="):
            return a.split("=", 1)[1]
    return None


def port_of(address, default):
    return int(address.rsplit(":", 1)[1]) if address else default


def check_capacity(c, name, args, server):
    """The session capacity the server computes from `args` equals their --max_sessions."""
    run = subprocess.run([server, *args, "--print_capacity"], capture_output=True, text=True,
                         timeout=120)
    refusal = "" if run.returncode == 0 else f": {run.stderr.strip()[-300:]}"
    if not c.check(run.returncode == 0,
                   f"{name}: mambabev-server --print_capacity accepts the args{refusal}"):
        return
    cap = json.loads(run.stdout)
    c.check(cap["session_capacity"] == cap["max_sessions"],
            f"{name}: --max_state_bytes {cap['max_state_bytes']} holds --max_sessions "
            f"{cap['max_sessions']} sessions of {cap['state_bytes_per_session']} bytes "
            f"({cap['model']}); capacity {cap['session_capacity']}")


def check_deployment(c, path, dep, gpu, server):
    name = f"{rel(path)} Deployment/{dep['metadata']['name']}"
    spec = dep["spec"]
    pod = spec["template"]["spec"]
    labels = spec["template"]["metadata"].get("labels", {})
    c.check(all(labels.get(k) == v for k, v in spec["selector"]["matchLabels"].items()),
            f"{name}: selector matches the pod template's labels")
    containers = [x for x in pod["containers"] if x["name"] == "server"]
    if not c.check(len(containers) == 1, f"{name}: has one container named server"):
        return None
    ct = containers[0]
    args = ct.get("args", [])
    check_capacity(c, name, args, server)
    grpc_port = port_of(flag(args, "listen"), 50051)
    metrics_port = port_of(flag(args, "metrics_listen"), 9464)
    ports = {p.get("name"): p["containerPort"] for p in ct.get("ports", [])}
    c.check(ports.get("grpc") == grpc_port,
            f"{name}: container port 'grpc' is the --listen port {grpc_port}")
    c.check(ports.get("metrics") == metrics_port,
            f"{name}: container port 'metrics' is the --metrics_listen port {metrics_port}")

    for probe in ("readinessProbe", "livenessProbe", "startupProbe"):
        p = ct.get(probe)
        if probe == "startupProbe" and p is None:
            continue
        c.check(p is not None and "grpc" in p and p["grpc"].get("port") == grpc_port,
                f"{name}: {probe} is a gRPC health probe on port {grpc_port}")

    grace_ms = int(flag(args, "shutdown_grace_ms") or 10000)
    pre_stop = 0
    hook = ct.get("lifecycle", {}).get("preStop", {})
    if "sleep" in hook:
        pre_stop = int(hook["sleep"]["seconds"])
    elif "exec" in hook:
        cmd = hook["exec"]["command"]
        if c.check(os.path.basename(cmd[0]) == "sleep" and len(cmd) == 2,
                   f"{name}: preStop is a sleep"):
            pre_stop = int(cmd[1])
    c.check(pre_stop > 0, f"{name}: preStop waits before SIGTERM ({pre_stop} s)")
    tgps = pod.get("terminationGracePeriodSeconds", 30)
    c.check(tgps > grace_ms / 1000 + pre_stop,
            f"{name}: terminationGracePeriodSeconds {tgps} > preStop {pre_stop} s + "
            f"--shutdown_grace_ms {grace_ms / 1000:g} s")

    psc = pod.get("securityContext", {})
    csc = ct.get("securityContext", {})
    non_root = (csc.get("runAsNonRoot", psc.get("runAsNonRoot")) is True and
                csc.get("runAsUser", psc.get("runAsUser", 0)) != 0)
    c.check(non_root, f"{name}: runs as non-root (runAsNonRoot, runAsUser != 0)")
    c.check(csc.get("readOnlyRootFilesystem") is True, f"{name}: read-only root filesystem")
    c.check(csc.get("allowPrivilegeEscalation") is False, f"{name}: no privilege escalation")
    c.check("ALL" in csc.get("capabilities", {}).get("drop", []),
            f"{name}: drops all capabilities")

    res = ct.get("resources", {})
    c.check(all(k in res.get(kind, {}) for kind in ("requests", "limits")
                for k in ("cpu", "memory")),
            f"{name}: cpu and memory requests and limits are set")
    gpus = int(res.get("limits", {}).get("nvidia.com/gpu", 0))
    device = flag(args, "device") or "cpu"
    if gpu:
        c.check(gpus >= 1, f"{name}: limits request nvidia.com/gpu")
        c.check(device.startswith("cuda"), f"{name}: --device is cuda ({device})")
    else:
        c.check(gpus == 0 and device == "cpu", f"{name}: CPU only (--device={device}, no GPU)")
    return {"name": dep["metadata"]["name"], "labels": labels, "grpc_port": grpc_port,
            "metrics_port_name": "metrics", "metrics_port": metrics_port, "args": args}


def check_kubernetes(c, server):
    kube = os.path.join(HERE, "kubernetes")
    found = {}
    for variant in ("cpu", "gpu"):
        objects = kustomize_objects(c, os.path.join(kube, variant))
        by_kind = {}
        for path, o in objects:
            by_kind.setdefault(o["kind"], []).append((path, o))
        deps = by_kind.get("Deployment", [])
        if not c.check(len(deps) == 1, f"kubernetes/{variant}: exactly one Deployment"):
            continue
        d = check_deployment(c, *deps[0], gpu=(variant == "gpu"), server=server)
        if d is None:
            continue
        found[variant] = d

        services = [o for _, o in by_kind.get("Service", [])]
        headless = [s for s in services if s["spec"].get("clusterIP") == "None"]
        if c.check(len(headless) == 1, f"kubernetes/{variant}: one headless Service"):
            svc = headless[0]
            sel = svc["spec"].get("selector", {})
            c.check(bool(sel) and all(d["labels"].get(k) == v for k, v in sel.items()),
                    f"kubernetes/{variant}: Service/{svc['metadata']['name']} selects the pods")
            sports = {p.get("name"): p for p in svc["spec"]["ports"]}
            g = sports.get("grpc", {})
            c.check(g.get("port") == d["grpc_port"] and
                    g.get("targetPort") in ("grpc", d["grpc_port"]),
                    f"kubernetes/{variant}: Service port grpc is {d['grpc_port']}")
            d["service"] = svc["metadata"]["name"]
            d["service_port"] = g.get("port")

        hpas = [o for _, o in by_kind.get("HorizontalPodAutoscaler", [])]
        if c.check(len(hpas) == 1, f"kubernetes/{variant}: one HorizontalPodAutoscaler"):
            hpa = hpas[0]["spec"]
            ref = hpa["scaleTargetRef"]
            c.check(ref["kind"] == "Deployment" and ref["name"] == d["name"],
                    f"kubernetes/{variant}: HPA scales Deployment/{d['name']}")
            c.check(any(m.get("type") == "Pods" and
                        m["pods"]["metric"]["name"] == "mambabev_queue_depth"
                        for m in hpa.get("metrics", [])),
                    f"kubernetes/{variant}: HPA targets the pods metric mambabev_queue_depth")
            c.check(hpa.get("minReplicas", 1) <= hpa["maxReplicas"],
                    f"kubernetes/{variant}: HPA minReplicas <= maxReplicas")

    adapter = load_yaml(os.path.join(kube, "prometheus-adapter", "config.yaml"))[0]
    rules = [r for r in adapter.get("rules", [])
             if "mambabev_queue_depth" in r.get("seriesQuery", "")]
    ok = len(rules) == 1
    if ok:
        r = rules[0]
        ov = r.get("resources", {}).get("overrides", {})
        ok = (ov.get("namespace", {}).get("resource") == "namespace" and
              ov.get("pod", {}).get("resource") == "pod" and
              r.get("name", {}).get("as", "mambabev_queue_depth") == "mambabev_queue_depth" and
              "<<.LabelMatchers>>" in r.get("metricsQuery", ""))
    c.check(ok, "prometheus-adapter: publishes mambabev_queue_depth per pod and namespace")
    return found


def check_state_tier(c, server, deployment):
    """kubernetes/state-tier: its patch, its Redis, and the server's acceptance of both."""
    component = os.path.join(HERE, "kubernetes", "state-tier")
    k = load_yaml(os.path.join(component, "kustomization.yaml"))[0]
    c.check(k.get("kind") == "Component", "state-tier: is a kustomize Component")
    objects = [o for r in k.get("resources", []) for o in load_yaml(os.path.join(component, r))]
    by_kind = {}
    for o in objects:
        by_kind.setdefault(o["kind"], []).append(o)
    added = []
    for patch in k.get("patches", []):
        target = patch.get("target", {})
        if target.get("kind") == "Deployment" and target.get("name") == deployment["name"]:
            added += [op["value"] for op in yaml.safe_load(patch["patch"])
                      if op.get("op") == "add" and op.get("path", "").endswith("/args/-")]
    address = flag(added, "session_state_redis")
    if not c.check(address is not None,
                   f"state-tier: patches Deployment/{deployment['name']} with --session_state_redis"):
        return
    host, port = address.rsplit(":", 1)
    services = {o["metadata"]["name"]: o for o in by_kind.get("Service", [])}
    svc = services.get(host)
    c.check(svc is not None and any(p["port"] == int(port) for p in svc["spec"]["ports"]),
            f"state-tier: --session_state_redis={address} is Service/{host}'s port")
    sets = by_kind.get("StatefulSet", [])
    if c.check(len(sets) == 1, "state-tier: one Redis StatefulSet"):
        pod = sets[0]["spec"]["template"]["spec"]
        redis = pod["containers"][0]
        args = redis.get("args", [])
        pairs = dict(zip(args[::2], args[1::2]))
        c.check(pairs.get("--save") == "" and pairs.get("--appendonly") == "no",
                "state-tier: Redis persists nothing (--save '', --appendonly no)")
        c.check("--maxmemory" in pairs and pairs.get("--maxmemory-policy") == "volatile-ttl",
                "state-tier: Redis bounds its memory and evicts the snapshots nearest expiry")
        ports = {p["name"]: p["containerPort"] for p in redis.get("ports", [])}
        c.check(ports.get("redis") == int(pairs.get("--port", "6379")),
                "state-tier: Redis's container port is its --port")
        sc = {**pod.get("securityContext", {}), **redis.get("securityContext", {})}
        c.check(sc.get("runAsNonRoot") is True and sc.get("readOnlyRootFilesystem") is True,
                "state-tier: Redis runs as non-root on a read-only root filesystem")
    check_capacity(c, "state-tier: the patched Deployment", deployment["args"] + added, server)


def check_haproxy_kubernetes(c, service, grpc_port, metrics_port):
    """deploy/haproxy: the proxy's Kubernetes objects against haproxy.cfg and the replicas."""
    here = os.path.join(HERE, "haproxy")
    k = load_yaml(os.path.join(here, "kustomization.yaml"))[0]
    objects = [o for r in k.get("resources", []) for o in load_yaml(os.path.join(here, r))]
    cfg = open(os.path.join(here, "haproxy.cfg")).read()
    bind = re.search(r"^\s*bind :(\d+) proto h2", cfg, re.M)
    template = re.search(r"^\s*server-template \S+ \d+ (\S+):(\d+) .*\bport (\d+)", cfg, re.M)
    c.check(template is not None and template.group(1) == service and
            int(template.group(2)) == grpc_port and int(template.group(3)) == metrics_port,
            f"haproxy.cfg: resolves {service}:{grpc_port} and checks /ready on port {metrics_port}")
    maps = [g["name"] for g in k.get("configMapGenerator", []) if "haproxy.cfg" in g.get("files", [])]
    deps = [o for o in objects if o["kind"] == "Deployment"]
    if not c.check(len(deps) == 1 and len(maps) == 1,
                   "haproxy: one Deployment and a ConfigMap made from haproxy.cfg"):
        return
    pod = deps[0]["spec"]["template"]["spec"]
    ct = pod["containers"][0]
    config_path = ct["args"][ct["args"].index("-f") + 1]
    volumes = {v["name"]: v for v in pod.get("volumes", [])}
    mounted = [m for m in ct.get("volumeMounts", [])
               if volumes.get(m["name"], {}).get("configMap", {}).get("name") == maps[0]]
    c.check(len(mounted) == 1 and
            os.path.join(mounted[0]["mountPath"], "haproxy.cfg") == config_path,
            f"haproxy: reads haproxy.cfg from its ConfigMap ({config_path})")
    ports = {p["name"]: p["containerPort"] for p in ct.get("ports", [])}
    c.check(bind is not None and ports.get("grpc") == int(bind.group(1)),
            "haproxy: its container port is haproxy.cfg's bind port")
    svc = [o for o in objects if o["kind"] == "Service"]
    c.check(len(svc) == 1 and any(p.get("targetPort") in ("grpc", ports.get("grpc"))
                                  for p in svc[0]["spec"]["ports"]),
            "haproxy: its Service reaches the proxies' grpc port")
    sc = {**pod.get("securityContext", {}), **ct.get("securityContext", {})}
    c.check(sc.get("runAsNonRoot") is True and sc.get("readOnlyRootFilesystem") is True,
            "haproxy: runs as non-root on a read-only root filesystem")


def check_prometheus(c, metrics_port_name):
    cfg = load_yaml(os.path.join(HERE, "prometheus", "prometheus.yml"))[0]
    jobs = [j for j in cfg.get("scrape_configs", []) if "kubernetes_sd_configs" in j]
    if not c.check(len(jobs) == 1, "prometheus.yml: one Kubernetes scrape job"):
        return
    job = jobs[0]
    c.check(any(sd.get("role") == "pod" for sd in job["kubernetes_sd_configs"]),
            "prometheus.yml: discovers pods")
    relabel = job.get("relabel_configs", [])
    c.check(any(r.get("action") == "keep" and
                r.get("source_labels") == ["__meta_kubernetes_pod_container_port_name"] and
                re.fullmatch(r.get("regex", ""), metrics_port_name)
                for r in relabel),
            f"prometheus.yml: keeps the container port named {metrics_port_name}")
    targets = {r.get("target_label"): r.get("source_labels") for r in relabel}
    c.check(targets.get("namespace") == ["__meta_kubernetes_namespace"] and
            targets.get("pod") == ["__meta_kubernetes_pod_name"],
            "prometheus.yml: attaches the namespace and pod labels the adapter maps")
    c.check(any(j.get("static_configs") for j in cfg["scrape_configs"]),
            "prometheus.yml: has a static example target")


def check_envoy(c, service, port):
    cfg = load_yaml(os.path.join(HERE, "envoy", "envoy.yaml"))[0]
    clusters = {cl["name"]: cl for cl in cfg["static_resources"]["clusters"]}
    routes = []
    for listener in cfg["static_resources"]["listeners"]:
        for chain in listener["filter_chains"]:
            for f in chain["filters"]:
                hcm = f.get("typed_config", {})
                c.check(hcm.get("codec_type") in ("HTTP2", "AUTO"),
                        f"envoy: listener {listener['name']} accepts HTTP/2")
                for vh in hcm.get("route_config", {}).get("virtual_hosts", []):
                    routes += vh.get("routes", [])
    if not c.check(bool(routes), "envoy: has routes"):
        return
    for r in routes:
        route = r.get("route", {})
        what = f"envoy: route {r['match']}"
        hashes = [h.get("header", {}).get("header_name", "").lower()
                  for h in route.get("hash_policy", [])]
        c.check("x-session-id" in hashes, f"{what} hashes on x-session-id")
        c.check(route.get("timeout") in ("0s", 0), f"{what} has no route timeout (long streams)")
        cl = clusters.get(route.get("cluster"))
        if not c.check(cl is not None, f"{what} names a defined cluster"):
            continue
        cname = f"envoy: cluster {cl['name']}"
        c.check(cl.get("lb_policy") in ("RING_HASH", "MAGLEV"),
                f"{cname} is consistent-hash ({cl.get('lb_policy')})")
        c.check(cl.get("type") == "STRICT_DNS", f"{cname} is STRICT_DNS")
        addrs = [e["endpoint"]["address"]["socket_address"]
                 for ep in cl["load_assignment"]["endpoints"] for e in ep["lb_endpoints"]]
        c.check(len(addrs) == 1 and addrs[0]["address"].split(".")[0] == service and
                addrs[0]["port_value"] == port,
                f"{cname} resolves the headless Service {service}:{port}")
        opts = cl.get("typed_extension_protocol_options", {}).get(
            "envoy.extensions.upstreams.http.v3.HttpProtocolOptions", {})
        c.check("http2_protocol_options" in opts.get("explicit_http_config", {}),
                f"{cname} speaks HTTP/2 upstream")
        c.check(any("grpc_health_check" in hc for hc in cl.get("health_checks", [])),
                f"{cname} checks gRPC health")


def server_metrics(c):
    """Names the server exports, with the series suffixes of histograms."""
    sources = glob.glob(os.path.join(HERE, "..", "server", "metrics", "*.cpp"))
    names = set()
    pattern = re.compile(r'Build(Counter|Gauge|Histogram|Summary)\(\)\s*\.Name\("([a-z_:]+)"\)')
    for src in sources:
        with open(src) as f:
            for kind, name in pattern.findall(f.read()):
                names.add(name)
                if kind in ("Histogram", "Summary"):
                    names |= {name + "_bucket", name + "_sum", name + "_count"}
    c.check(bool(names), "server/metrics: metric names found")
    return names


def referenced_metrics(text):
    return set(re.findall(r"\bmambabev_[a-z_]+[a-z]\b", text))


def check_metric_names(c, exported):
    files = [os.path.join(HERE, p) for p in (
        "prometheus/alerts.yml", "grafana/mambabev-dashboard.json",
        "kubernetes/common/hpa.yaml", "kubernetes/prometheus-adapter/config.yaml")]
    for path in files:
        with open(path) as f:
            unknown = sorted(referenced_metrics(f.read()) - exported)
        c.check(not unknown, f"{rel(path)}: names only exported metrics"
                + (f" (unknown: {', '.join(unknown)})" if unknown else ""))


def check_dashboard(c, rules_out):
    path = os.path.join(HERE, "grafana", "mambabev-dashboard.json")
    with open(path) as f:
        dash = json.load(f)
    panels = [p for p in dash.get("panels", []) if p.get("type") != "row"]
    exprs = []
    for p in panels:
        targets = [t.get("expr", "") for t in p.get("targets", [])]
        c.check(bool(targets) and all(targets), f"dashboard: panel '{p.get('title')}' has queries")
        exprs += targets
    c.check(len({p["id"] for p in panels}) == len(panels), "dashboard: panel ids are unique")
    if rules_out:
        # Grafana's variables replaced by values Prometheus accepts.
        subst = {"$__rate_interval": "5m", "$__interval": "1m", "$namespace": ".*", "$pod": ".*"}
        rules = []
        for i, e in enumerate(exprs):
            for k, v in subst.items():
                e = e.replace(k, v)
            rules.append({"record": f"dashboard:query_{i}", "expr": e})
        with open(rules_out, "w") as f:
            yaml.safe_dump({"groups": [{"name": "dashboard", "rules": rules}]}, f)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dashboard-rules", help="write the dashboard's queries as a rules file here")
    ap.add_argument("--server", required=True, help="the mambabev-server binary")
    a = ap.parse_args()
    c = Checker()
    found = check_kubernetes(c, a.server)
    cpu = found.get("cpu", {})
    check_prometheus(c, cpu.get("metrics_port_name", "metrics"))
    if "service" in cpu:
        check_envoy(c, cpu["service"], cpu["service_port"])
        check_haproxy_kubernetes(c, cpu["service"], cpu["service_port"], cpu["metrics_port"])
    if "args" in cpu:
        check_state_tier(c, a.server, cpu)
    check_metric_names(c, server_metrics(c))
    check_dashboard(c, a.dashboard_rules)
    if c.failures:
        print(f"check_manifests: {c.failures} check(s) failed")
        return 1
    print("check_manifests: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
