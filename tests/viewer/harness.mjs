// The processes the viewer's Node tests drive: build/bin/mambabev-server with --viewer_listen,
// mambabev-scene synth for a synthetic scene, and
// mambabev-client stream / sessions against the server. Binary paths come from the environment
// CTest sets (tests/CMakeLists.txt): MAMBABEV_SERVER_BINARY, MAMBABEV_CLIENT_BINARY,
// MAMBABEV_SCENE_BINARY.
import { spawn, spawnSync } from "node:child_process";
import { mkdtempSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { createRequire } from "node:module";
import { tmpdir } from "node:os";
import path from "node:path";
import { createInterface } from "node:readline";
import { fileURLToPath } from "node:url";

const here = path.dirname(fileURLToPath(import.meta.url));
// The npm packages of tools/node (installed by tools/setup.sh).
export const requireTool = createRequire(path.join(here, "../../tools/node/package.json"));

const binary = (name) => {
  const value = process.env[name];
  if (!value) throw new Error(`${name} is not set (run through CTest)`);
  return value;
};

// A directory removed when the process exits.
export function scratchDir(prefix) {
  const dir = mkdtempSync(path.join(tmpdir(), prefix));
  process.on("exit", () => rmSync(dir, { recursive: true, force: true }));
  return dir;
}

function run(command, args) {
  const result = spawnSync(command, args, { encoding: "utf8" });
  if (result.status !== 0) {
    throw new Error(`${path.basename(command)} ${args.join(" ")} exited ${result.status}:\n` +
                    `${result.stdout}\n${result.stderr}`);
  }
  return result.stdout;
}

// A synthetic scene of `frames` keyframes at 224x126 (the small preset's content size).
export function makeScene(dir, frames, seed) {
  run(binary("MAMBABEV_SCENE_BINARY"), ["synth", `--out=${dir}`, `--frames=${frames}`,
      `--seed=${seed}`, "--width=224", "--height=126", "--objects=10"]);
  return dir;
}

// "<token> <tenant>" lines, written to a file in `dir`; returns its path.
export function tokensFile(dir, tokens) {
  const file = path.join(dir, "tokens.txt");
  writeFileSync(file, Object.entries(tokens).map(([token, tenant]) => `${token} ${tenant}\n`).join(""));
  return file;
}

// Starts the server with `flags` (the model's among them; none: the built-in trained model) and
// waits for its `serving` line; resolves to its addresses,
// its log so far (log()) and stop(). The process is killed when the test process exits.
export async function startServer(flags) {
  const child = spawn(binary("MAMBABEV_SERVER_BINARY"), [
    "--listen=127.0.0.1:0", "--metrics_listen=127.0.0.1:0", "--viewer_listen=127.0.0.1:0",
    "--threads=1", "--preprocess_threads=1", "--max_session_fps=0", ...flags,
  ], { stdio: ["ignore", "inherit", "pipe"] });
  process.on("exit", () => child.kill("SIGKILL"));
  const ports = {};
  const log = [];
  await new Promise((resolve, reject) => {
    createInterface({ input: child.stderr }).on("line", (line) => {
      log.push(line);
      const port = / port=(\d+)/.exec(line);
      for (const event of ["listening", "viewer_listening", "metrics_listening"]) {
        if (port && line.includes(` ${event} `)) ports[event] = Number(port[1]);
      }
      if (line.includes(" serving ")) resolve();
    });
    child.on("exit", (code) => reject(new Error(`the server exited ${code}:\n${log.join("\n")}`)));
  });
  return {
    grpc: `127.0.0.1:${ports.listening}`,
    viewer: `127.0.0.1:${ports.viewer_listening}`,
    metrics: `127.0.0.1:${ports.metrics_listening}`,
    log: () => log.join("\n"),
    stop: () => child.kill("SIGTERM"),
  };
}

const clientArgs = (server, tokenFile) =>
  [`--server=${server.grpc}`, ...(tokenFile ? [`--token_file=${tokenFile}`] : [])];

// mambabev-client stream of `scene` as `session` (detections scoring `scoreThreshold` or more;
// `realtime`: paced at the scene's rate); resolves to its results (results.jsonl, the
// gRPC results as JSON with the proto's field names) once it has exited 0.
export function streamScene(server, { scene, session, out, tokenFile, realtime = false, scoreThreshold = 0 }) {
  const args = ["stream", ...clientArgs(server, tokenFile), `--scene=${scene}`, `--out=${out}`,
                `--session=${session}`, `--score_threshold=${scoreThreshold}`,
                ...(realtime ? ["--realtime"] : [])];
  return new Promise((resolve, reject) => {
    const child = spawn(binary("MAMBABEV_CLIENT_BINARY"), args, { stdio: ["ignore", "ignore", "inherit"] });
    child.on("exit", (code) => {
      if (code !== 0) return reject(new Error(`mambabev-client stream exited ${code}`));
      resolve(readFileSync(path.join(out, "results.jsonl"), "utf8").trim().split("\n").map(JSON.parse));
    });
  });
}

// Ends `session` (mambabev-client sessions --end).
export function endSession(server, session, tokenFile) {
  run(binary("MAMBABEV_CLIENT_BINARY"),
      ["sessions", ...clientArgs(server, tokenFile), `--session=${session}`, "--end"]);
}

// The value of one sample of the server's /metrics ("name{labels}"); undefined when absent.
export async function metric(server, sample) {
  const text = await (await fetch(`http://${server.metrics}/metrics`)).text();
  const line = text.split("\n").find((l) => l.startsWith(sample + " "));
  return line === undefined ? undefined : Number(line.slice(sample.length + 1));
}

// Resolves with the first of `emitter`'s `event` for which `accept(value)` holds.
export function nextEvent(emitter, event, accept = () => true) {
  return new Promise((resolve) => {
    const listener = (value) => {
      if (!accept(value)) return;
      emitter.off(event, listener);
      resolve(value);
    };
    emitter.on(event, listener);
  });
}
