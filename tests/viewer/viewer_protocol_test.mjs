// The live viewer through the Foxglove WebSocket protocol's published client library
// (@foxglove/ws-protocol over ws) against mambabev-server streaming a synthetic scene, with
// tokens for two tenants: advertise when a session has a result, one SceneUpdate per frame in
// order with the gRPC result's detections (count and positions), unadvertise when the session
// ends; each tenant sees only its sessions, an unknown token is answered 401, the viewer past
// --max_viewers 503 (counted on /metrics), and client operations other than subscribing are
// refused with an error status.
// Usage (CTest, tests/CMakeLists.txt): node viewer_protocol_test.mjs
import assert from "node:assert/strict";
import { writeFileSync } from "node:fs";
import path from "node:path";

import {
  endSession, makeScene, metric, nextEvent, requireTool, scratchDir, startServer, streamScene,
  tokensFile,
} from "./harness.mjs";

const { FoxgloveClient } = requireTool("@foxglove/ws-protocol");
const WebSocket = requireTool("ws");

setTimeout(() => { console.error("viewer_protocol_test: timed out"); process.exit(1); }, 150_000).unref();

const dir = scratchDir("viewer-protocol-");
const scene = makeScene(path.join(dir, "scene"), 4, 7);
const tokens = tokensFile(dir, { "tok-alpha": "alpha", "tok-beta": "beta" });
const alphaToken = path.join(dir, "alpha.token");
const betaToken = path.join(dir, "beta.token");
writeFileSync(alphaToken, "tok-alpha\n");
writeFileSync(betaToken, "tok-beta\n");
// The small preset with random weights: every frame has detections (its most, 100).
const server = await startServer(["--preset=small", `--auth_tokens_file=${tokens}`, "--max_viewers=2"]);
const url = `ws://${server.viewer}/`;

// The HTTP status an upgrade is refused with.
function refusal(target, headers = {}) {
  return new Promise((resolve, reject) => {
    const ws = new WebSocket(target, [FoxgloveClient.SUPPORTED_SUBPROTOCOL], { headers });
    ws.on("unexpected-response", (_request, response) => resolve(response.statusCode));
    ws.on("open", () => reject(new Error(`${target} was accepted`)));
    ws.on("error", () => {});
  });
}

// A connected client (serverInfo read), recording every advertisement, unadvertisement,
// status and message.
async function connect(target, headers = {}) {
  const ws = new WebSocket(target, [FoxgloveClient.SUPPORTED_SUBPROTOCOL], { headers });
  const client = new FoxgloveClient({ ws });
  const seen = { advertised: [], unadvertised: [], statuses: [], messages: [] };
  client.on("advertise", (channels) => seen.advertised.push(...channels));
  client.on("unadvertise", (ids) => seen.unadvertised.push(...ids));
  client.on("status", (status) => seen.statuses.push(status));
  client.on("message", ({ subscriptionId, data }) => seen.messages.push(
      { subscriptionId, update: JSON.parse(new TextDecoder().decode(data)) }));
  const info = await nextEvent(client, "serverInfo");
  assert.equal(info.name, "mambabev-server");
  assert.equal(ws.protocol, FoxgloveClient.SUPPORTED_SUBPROTOCOL);
  return { client, ws, seen };
}

const waitFor = async (condition, what) => {
  for (let i = 0; i < 600 && !condition(); ++i) await new Promise((r) => setTimeout(r, 50));
  assert.ok(condition(), `never: ${what}`);
};

// The update's detection cubes (every entity but the last, the ego).
const detectionsOf = (update) => update.entities.slice(0, -1);
const frameIndexOf = (update) => Number(update.entities.at(-1).metadata.find((m) => m.key === "frame_index").value);

// One SceneUpdate equals one gRPC result: as many cubes as detections, at the same positions.
function assertSameScene(update, result, what) {
  const detections = result.detections;
  const cubes = detectionsOf(update);
  assert.equal(cubes.length, detections.length, `${what}: cubes`);
  assert.ok(detections.length > 0, `${what}: some detections`);
  cubes.forEach((entity, i) => {
    const position = entity.cubes[0].pose.position;
    const center = detections[i].ego_box.center;
    assert.deepEqual([position.x, position.y, position.z], [center.x, center.y, center.z],
                     `${what}: detection ${i}`);
    assert.equal(entity.metadata[0].value, detections[i].class_name);
  });
  assert.equal(frameIndexOf(update), Number(result.frame_index), `${what}: frame index`);
}

// ---- tokens
assert.equal(await refusal(url), 401, "no token");
assert.equal(await refusal(`${url}?token=tok-nobody`), 401, "unknown token");
const alpha = await connect(`${url}?token=tok-alpha`);
const beta = await connect(url, { Authorization: "Bearer tok-beta" });
assert.equal(await refusal(`${url}?token=tok-alpha`), 503, "past --max_viewers");
console.log("tokens and the viewer limit: ok");

// ---- a session appears at its first result; each tenant sees its own
const first = await streamScene(server, { scene, session: "alpha-drive", out: path.join(dir, "a1"), tokenFile: alphaToken });
await streamScene(server, { scene, session: "beta-drive", out: path.join(dir, "b1"), tokenFile: betaToken });
await waitFor(() => alpha.seen.advertised.length > 0 && beta.seen.advertised.length > 0, "advertised");
// Another tenant's channel cannot be subscribed to. The answer also comes after any advertisement
// beta's session could have sent alpha (beta had its own before the request).
alpha.client.subscribe(beta.seen.advertised[0].id);
await waitFor(() => alpha.seen.statuses.length === 1, "a status for beta's channel");
assert.equal(alpha.seen.statuses[0].level, 2);
assert.equal(alpha.seen.statuses[0].message, `subscribe: no channel ${beta.seen.advertised[0].id}`);
assert.equal(alpha.seen.messages.length, 0);
assert.deepEqual(alpha.seen.advertised.map((c) => c.topic), ["/tenants/alpha/sessions/alpha-drive/scene"]);
assert.deepEqual(beta.seen.advertised.map((c) => c.topic), ["/tenants/beta/sessions/beta-drive/scene"]);
const channel = alpha.seen.advertised[0];
assert.equal(channel.encoding, "json");
assert.equal(channel.schemaName, "foxglove.SceneUpdate");
assert.equal(channel.schemaEncoding, "jsonschema");
console.log("advertise per tenant: ok");

// ---- subscribed: the latest result at once, then one update per frame, in order
const subscription = alpha.client.subscribe(channel.id);
await waitFor(() => alpha.seen.messages.length === 1, "the latest scene");
assertSameScene(alpha.seen.messages[0].update, first.at(-1), "latest");
const second = await streamScene(server, { scene, session: "alpha-drive", out: path.join(dir, "a2"), tokenFile: alphaToken });
assert.equal(second.length, 4);
await waitFor(() => alpha.seen.messages.length === 1 + second.length, "an update per frame");
second.forEach((result, i) => {
  const { subscriptionId, update } = alpha.seen.messages[1 + i];
  assert.equal(subscriptionId, subscription);
  assertSameScene(update, result, `frame ${i}`);
});
assert.equal(beta.seen.messages.length, 0);
console.log("one SceneUpdate per frame, as the gRPC results: ok");

// ---- read-only: publishing and parameters are refused, nothing changes
alpha.client.advertise({ topic: "/injected", encoding: "json", schemaName: "foxglove.SceneUpdate" });
alpha.client.setParameters([{ name: "x", value: 1 }]);
await waitFor(() => alpha.seen.statuses.length === 3, "statuses for advertise and setParameters");
assert.match(alpha.seen.statuses[1].message, /^advertise is not supported/);
assert.match(alpha.seen.statuses[2].message, /^setParameters is not supported/);
assert.ok(beta.seen.advertised.every((c) => c.topic !== "/injected"));
console.log("read-only: ok");

// ---- the session ends: unadvertised
endSession(server, "alpha-drive", alphaToken);
endSession(server, "beta-drive", betaToken);
await waitFor(() => alpha.seen.unadvertised.length === 1 && beta.seen.unadvertised.length === 1, "unadvertised");
assert.deepEqual(alpha.seen.unadvertised, [channel.id]);
assert.deepEqual(beta.seen.unadvertised, [beta.seen.advertised[0].id]);
console.log("unadvertise: ok");

// ---- the refusals, counted
assert.equal(await metric(server, 'mambabev_viewer_refused_total{reason="unauthenticated"}'), 2);
assert.equal(await metric(server, 'mambabev_viewer_refused_total{reason="viewer_limit"}'), 1);
assert.equal(await metric(server, "mambabev_viewers"), 2);
assert.equal(await metric(server, 'mambabev_viewer_skipped_messages_total{reason="viewer_queue"}'), 0);
console.log("metrics: ok");

alpha.client.close();
beta.client.close();
server.stop();
console.log("viewer_protocol_test: passed");
