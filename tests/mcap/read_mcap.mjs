// Reads an MCAP file with the independent reader @mcap/core (tools/node) twice, and prints what
// it found as one JSON object for the C++ test to compare with what it wrote:
//   - linearly (McapStreamReader, CRCs validated): every record's opcode, in file order;
//   - through the summary (McapIndexedReader): schemas, channels, statistics, chunk indexes, and
//     the messages as a reader that seeks by the indexes sees them (log-time order).
// Usage: node read_mcap.mjs FILE
import { readFile, open } from "node:fs/promises";
import { createRequire } from "node:module";
import path from "node:path";
import { fileURLToPath } from "node:url";

const here = path.dirname(fileURLToPath(import.meta.url));
const require = createRequire(path.join(here, "../../tools/node/package.json"));
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");

const file = process.argv[2];
const text = (bytes) => new TextDecoder().decode(bytes);

const linear = new McapStreamReader({ validateCrcs: true });
linear.append(new Uint8Array(await readFile(file)));
const records = [];
for (let r; (r = linear.nextRecord()) !== undefined; ) records.push(r.type);
if (!linear.done()) throw new Error("the stream reader did not reach the end of the file");

const handle = await open(file, "r");
const { size } = await handle.stat();
const readable = {
  size: async () => BigInt(size),
  read: async (offset, length) => {
    const buffer = new Uint8Array(Number(length));
    await handle.read(buffer, 0, Number(length), Number(offset));
    return buffer;
  },
};
const reader = await McapIndexedReader.Initialize({ readable });
const messages = [];
for await (const m of reader.readMessages()) {
  messages.push({ channelId: m.channelId, sequence: m.sequence, logTime: m.logTime.toString(),
                  publishTime: m.publishTime.toString(), data: text(m.data) });
}
await handle.close();
const stats = reader.statistics;
console.log(JSON.stringify({
  records,
  profile: reader.header.profile,
  library: reader.header.library,
  schemas: [...reader.schemasById.values()].map((s) => ({ id: s.id, name: s.name,
                                                        encoding: s.encoding, data: text(s.data) })),
  channels: [...reader.channelsById.values()].map((c) => ({ id: c.id, topic: c.topic,
    schemaId: c.schemaId, messageEncoding: c.messageEncoding,
    metadata: Object.fromEntries(c.metadata) })),
  statistics: { messageCount: stats.messageCount.toString(), chunkCount: stats.chunkCount,
                channelCount: stats.channelCount, schemaCount: stats.schemaCount,
                messageStartTime: stats.messageStartTime.toString(),
                messageEndTime: stats.messageEndTime.toString() },
  chunkIndexes: reader.chunkIndexes.length,
  messages,
}));
