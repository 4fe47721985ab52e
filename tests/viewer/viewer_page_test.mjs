// The viewer page (server/viewer/web/index.html) as a person sees it: Debian's chromium, headless,
// driven by playwright-core, loads http://<viewer>/?token=... while mambabev-client streams a
// synthetic scene in real time. Asserts the session list (the session appears, then goes when it
// ends), that the canvas changes from frame to frame, and that a detection of the last frame is
// drawn in its class colour at the pixel its gRPC position maps to; the front camera's JPEG shown
// and follow-ego offered (the session's transforms are advertised). With
// MAMBABEV_VIEWER_SCREENSHOT=FILE it saves a screenshot of the page there (docs/viewer.png).
// Usage (CTest, tests/CMakeLists.txt): node viewer_page_test.mjs
import assert from "node:assert/strict";
import { readFileSync, writeFileSync } from "node:fs";
import path from "node:path";

import {
  endSession, makeScene, nextEvent, requireTool, scratchDir, startServer, streamScene, tokensFile,
} from "./harness.mjs";

const { chromium } = requireTool("playwright-core");
const { FoxgloveClient } = requireTool("@foxglove/ws-protocol");
const WebSocket = requireTool("ws");

setTimeout(() => { console.error("viewer_page_test: timed out"); process.exit(1); }, 170_000).unref();

const kFrames = 12;
const dir = scratchDir("viewer-page-");
const scene = makeScene(path.join(dir, "scene"), kFrames, 7);
const tokenFile = path.join(dir, "page.token");
writeFileSync(tokenFile, "tok-page\n");
// The built-in trained model (trained on such scenes): its confident detections are the objects.
const server = await startServer([`--auth_tokens_file=${tokensFile(dir, { "tok-page": "fleet" })}`]);

// The scenes as the protocol sends them, by frame index (the expected colours).
const sent = new Map();
const ws = new WebSocket(`ws://${server.viewer}/?token=tok-page`, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const observer = new FoxgloveClient({ ws });
observer.on("advertise", (channels) => channels.filter((c) => c.schemaName === "foxglove.SceneUpdate")
                                                .forEach((c) => observer.subscribe(c.id)));
observer.on("message", ({ data }) => {
  const update = JSON.parse(new TextDecoder().decode(data));
  sent.set(update.entities.at(-1).metadata.find((m) => m.key === "frame_index").value, update);
});
await nextEvent(observer, "serverInfo");

const browser = await chromium.launchPersistentContext(path.join(dir, "chromium-profile"), {
  executablePath: process.env.MAMBABEV_CHROMIUM ?? "/usr/bin/chromium",
  headless: true,
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"],
  viewport: { width: 1000, height: 720 },
});
const page = browser.pages()[0] ?? await browser.newPage();
const pageErrors = [];
page.on("pageerror", (error) => pageErrors.push(error.message));
await page.goto(`http://${server.viewer}/?token=tok-page`);
await page.waitForFunction(() => document.getElementById("status").textContent.startsWith("connected to"));

// ---- the session appears in the list once its first result is out
const streamed = streamScene(server, { scene, session: "page-drive", out: path.join(dir, "out"), tokenFile,
                                      realtime: true, scoreThreshold: 0.3 });
await page.waitForSelector("#sessions li");
assert.deepEqual(await page.locator("#sessions li").allTextContents(), ["page-drive"]);
await page.click("#sessions li");
console.log("session list: ok");

// ---- the canvas changes from frame to frame
const frameShown = () => page.locator("#frame").textContent();
await page.waitForFunction(() => /^\d+$/.test(document.getElementById("frame").textContent));
const firstFrame = Number(await frameShown());
const firstPicture = await page.evaluate(() => document.getElementById("bev").toDataURL());
await page.waitForFunction((shown) => Number(document.getElementById("frame").textContent) > shown, firstFrame);
const secondPicture = await page.evaluate(() => document.getElementById("bev").toDataURL());
assert.notEqual(secondPicture, firstPicture);
console.log(`the canvas changed between frames ${firstFrame} and ${await frameShown()}: ok`);

// ---- the front camera's image, decoded by the browser from the bytes as sent; follow-ego offered
await page.waitForFunction(() => document.getElementById("camera").naturalWidth > 0);
const sceneJson = JSON.parse(readFileSync(path.join(scene, "scene.json"), "utf8"));
const front = sceneJson.frames[0].cameras.find((c) => c.name === "CAM_FRONT");
assert.deepEqual(await page.evaluate(() => {
  const camera = document.getElementById("camera");
  return [camera.naturalWidth, camera.naturalHeight];
}), [front.width, front.height]);
assert.equal(await page.locator("#follow").isEnabled(), true);
console.log("the front camera shown, follow-ego offered: ok");

// ---- the last frame: a detection drawn in its class colour where its position maps to
const results = await streamed;
assert.equal(results.length, kFrames);
const last = results.at(-1);
await page.waitForFunction((index) => document.getElementById("frame").textContent === String(index),
                           Number(last.frame_index));
const { width, height, rangeM } = await page.evaluate(() => {
  const canvas = document.getElementById("bev");
  return { width: canvas.width, height: canvas.height, rangeM: Number(canvas.dataset.rangeM) };
});
const scale = width / (2 * rangeM);
const toPixel = ({ x, y }) => [Math.floor(width / 2 - y * scale), Math.floor(height / 2 - x * scale)];
// The best-scoring detection well inside the view whose centre no better one's box covers (the
// page draws the better ones on top).
const reach = (box) => Math.hypot(box.length, box.width) / 2;
const chosen = last.detections.findIndex((d, i) =>
  Math.abs(d.ego_box.center.x) < rangeM - 8 && Math.abs(d.ego_box.center.y) < rangeM - 8 &&
  last.detections.slice(0, i).every((better) =>
    Math.hypot(better.ego_box.center.x - d.ego_box.center.x, better.ego_box.center.y - d.ego_box.center.y) >
        reach(better.ego_box) + 0.5));
assert.ok(chosen >= 0, "a detection to look at");
const [u, v] = toPixel(last.detections[chosen].ego_box.center);
const pixel = await page.evaluate(([px, py]) =>
    Array.from(document.getElementById("bev").getContext("2d").getImageData(px, py, 1, 1).data), [u, v]);
const colour = sent.get(String(last.frame_index)).entities[chosen].cubes[0].color;
assert.deepEqual(pixel, [Math.round(colour.r * 255), Math.round(colour.g * 255), Math.round(colour.b * 255), 255],
                 `detection ${chosen} at (${u}, ${v})`);
console.log(`detection ${chosen} of frame ${last.frame_index} drawn at pixel (${u}, ${v}): ok`);

if (process.env.MAMBABEV_VIEWER_SCREENSHOT) {
  await page.screenshot({ path: process.env.MAMBABEV_VIEWER_SCREENSHOT });
}

// ---- follow-ego off: the same last frame turned to the world's axes (the ego's yaw is not 0)
const following = await page.evaluate(() => document.getElementById("bev").toDataURL());
await page.uncheck("#follow");
assert.notEqual(await page.evaluate(() => document.getElementById("bev").toDataURL()), following);
await page.check("#follow");
assert.equal(await page.evaluate(() => document.getElementById("bev").toDataURL()), following);
console.log("follow-ego off turns the view to the world frame: ok");

// ---- the session ends: gone from the list
endSession(server, "page-drive", tokenFile);
await page.waitForFunction(() => document.querySelectorAll("#sessions li").length === 0);
assert.deepEqual(pageErrors, []);
console.log("the ended session left the list: ok");

await browser.close();
observer.close();
server.stop();
console.log("viewer_page_test: passed");
