// The live viewer through the Foxglove WebSocket protocol's published client library
// (@foxglove/ws-protocol over ws) against mambabev-server streaming a synthetic scene, with
// tokens for two tenants: advertise when a session has a frame, one SceneUpdate per frame in
// order with the gRPC result's detections (count and positions), per frame the FrameTransforms of
// the scene's ego pose and the subscribed camera's CompressedImage with the JPEG's bytes as sent
// (none copied before a subscription), unadvertise of every channel when the session ends; each
// tenant sees only its sessions, an unknown token is answered 401, the viewer past
// --max_viewers 503 (counted on /metrics), and client operations other than subscribing are
// refused with an error status.
// Usage (CTest, tests/CMakeLists.txt): node viewer_protocol_test.mjs
import assert from "node:assert/strict";
import { readFileSync, writeFileSync } from "node:fs";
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
const sceneJson = JSON.parse(readFileSync(path.join(scene, "scene.json"), "utf8"));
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

// A session's topics, in the order they are advertised: the scene at its first frame, then its
// transforms and a channel per camera (the scene's are JPEGs).
const topicsOf = (session) => [`${session}/scene`, `${session}/tf`,
                               ...sceneJson.cameras.map((camera) => `${session}/${camera}/image`)];

// ---- a session appears at its first frame; each tenant sees its own
const first = await streamScene(server, { scene, session: "alpha-drive", out: path.join(dir, "a1"), tokenFile: alphaToken });
await streamScene(server, { scene, session: "beta-drive", out: path.join(dir, "b1"), tokenFile: betaToken });
const channelCount = topicsOf("").length;
await waitFor(() => alpha.seen.advertised.length === channelCount &&
                    beta.seen.advertised.length === channelCount, "advertised");
// Another tenant's channels cannot be subscribed to. The answers also come after any
// advertisement beta's session could have sent alpha (beta had its own before the request).
for (const betaChannel of beta.seen.advertised) alpha.client.subscribe(betaChannel.id);
await waitFor(() => alpha.seen.statuses.length === channelCount, "a status per channel of beta's");
beta.seen.advertised.forEach((betaChannel, i) => {
  assert.equal(alpha.seen.statuses[i].level, 2);
  assert.equal(alpha.seen.statuses[i].message, `subscribe: no channel ${betaChannel.id}`);
});
assert.equal(alpha.seen.messages.length, 0);
assert.deepEqual(alpha.seen.advertised.map((c) => c.topic), topicsOf("/tenants/alpha/sessions/alpha-drive"));
assert.deepEqual(beta.seen.advertised.map((c) => c.topic), topicsOf("/tenants/beta/sessions/beta-drive"));
const [channel, transforms, frontCamera] = alpha.seen.advertised;
assert.equal(channel.encoding, "json");
assert.equal(channel.schemaName, "foxglove.SceneUpdate");
assert.equal(channel.schemaEncoding, "jsonschema");
assert.equal(transforms.schemaName, "foxglove.FrameTransform");
assert.equal(frontCamera.topic, "/tenants/alpha/sessions/alpha-drive/CAM_FRONT/image");
assert.equal(frontCamera.schemaName, "foxglove.CompressedImage");
// Nobody subscribed to a camera: no image was copied.
assert.equal(await metric(server, "mambabev_viewer_image_bytes_total"), 0);
console.log("advertise per tenant: ok");

// ---- subscribed: the latest result at once, then per frame its transforms, its front camera's
// image and its scene, each in frame order
const transformSubscription = alpha.client.subscribe(transforms.id);
const imageSubscription = alpha.client.subscribe(frontCamera.id);
const subscription = alpha.client.subscribe(channel.id);
const received = (id) => alpha.seen.messages.filter((m) => m.subscriptionId === id).map((m) => m.update);
await waitFor(() => received(subscription).length === 1, "the latest scene");
assertSameScene(received(subscription)[0], first.at(-1), "latest");
const second = await streamScene(server, { scene, session: "alpha-drive", out: path.join(dir, "a2"), tokenFile: alphaToken });
assert.equal(second.length, 4);
const perFrame = 1 + sceneJson.cameras.length;  // world -> ego, ego -> each camera
await waitFor(() => received(subscription).length === 1 + second.length &&
                    received(transformSubscription).length === second.length * perFrame &&
                    received(imageSubscription).length === second.length, "every frame's messages");
second.forEach((result, i) => assertSameScene(received(subscription)[1 + i], result, `frame ${i}`));
let imageBytes = 0;
sceneJson.frames.forEach((frame, i) => {
  const time = { sec: Math.floor(frame.timestamp_us / 1e6), nsec: (frame.timestamp_us % 1e6) * 1000 };
  const [ego, ...cameras] = received(transformSubscription).slice(i * perFrame, (i + 1) * perFrame);
  const [w, x, y, z] = frame.ego_pose.rotation;
  assert.deepEqual(ego, {
    timestamp: time, parent_frame_id: "world", child_frame_id: "ego",
    translation: Object.fromEntries(["x", "y", "z"].map((k, j) => [k, frame.ego_pose.translation[j]])),
    rotation: { x, y, z, w },
  }, `frame ${i}: world -> ego`);
  assert.deepEqual(cameras.map((c) => c.child_frame_id), sceneJson.cameras);
  cameras.forEach((c, j) => {
    assert.equal(c.parent_frame_id, "ego");
    assert.deepEqual(Object.values(c.translation), frame.cameras[j].camera_to_ego.translation);
  });
  const image = received(imageSubscription)[i];
  const jpeg = readFileSync(path.join(scene, frame.cameras[0].image));
  assert.deepEqual(image.timestamp, time);
  assert.equal(image.frame_id, "CAM_FRONT");
  assert.equal(image.format, "jpeg");
  assert.ok(Buffer.from(image.data, "base64").equals(jpeg), `frame ${i}: the JPEG as sent`);
  imageBytes += jpeg.length;
});
assert.equal(await metric(server, "mambabev_viewer_image_bytes_total"), imageBytes);
assert.equal(beta.seen.messages.length, 0);
console.log("one SceneUpdate, its FrameTransforms and the front camera's JPEG per frame: ok");

// ---- read-only: publishing and parameters are refused, nothing changes
alpha.client.advertise({ topic: "/injected", encoding: "json", schemaName: "foxglove.SceneUpdate" });
alpha.client.setParameters([{ name: "x", value: 1 }]);
await waitFor(() => alpha.seen.statuses.length === channelCount + 2, "statuses for advertise and setParameters");
assert.match(alpha.seen.statuses[channelCount].message, /^advertise is not supported/);
assert.match(alpha.seen.statuses[channelCount + 1].message, /^setParameters is not supported/);
assert.ok(beta.seen.advertised.every((c) => c.topic !== "/injected"));
console.log("read-only: ok");

// ---- the session ends: unadvertised
endSession(server, "alpha-drive", alphaToken);
endSession(server, "beta-drive", betaToken);
await waitFor(() => alpha.seen.unadvertised.length === channelCount &&
                    beta.seen.unadvertised.length === channelCount, "unadvertised");
const sorted = (ids) => [...ids].sort((a, b) => a - b);
assert.deepEqual(sorted(alpha.seen.unadvertised), sorted(alpha.seen.advertised.map((c) => c.id)));
assert.deepEqual(sorted(beta.seen.unadvertised), sorted(beta.seen.advertised.map((c) => c.id)));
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
