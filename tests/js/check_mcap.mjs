// Read an MCAP file with Foxglove's own TypeScript reader (@mcap/core, the library Foxglove uses):
// indexed read of every message (per-topic log times must not go backwards, every payload must be JSON,
// every schema JSON Schema), then a streamed read of every record with CRC validation.
// Usage: node check_mcap.mjs FILE.mcap  -> one JSON line {messages, topics, records, stats, metadata, chunks, counts}
// Set up once: cd tests/js && npm ci
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { decompress } from "fzstd";
import { open, readFile } from "node:fs/promises";

const path = process.argv[2];
const fh = await open(path, "r");
const size = (await fh.stat()).size;
const readable = {
  size: async () => BigInt(size),
  read: async (offset, length) => {
    const buf = new Uint8Array(Number(length));
    await fh.read(buf, 0, Number(length), Number(offset));
    return buf;
  },
};
const decompressHandlers = { zstd: (data, size) => decompress(data, new Uint8Array(Number(size))) };
const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
const byTopic = {};
let n = 0;
let last = {};
for await (const msg of reader.readMessages()) {
  const ch = reader.channelsById.get(msg.channelId);
  const sch = reader.schemasById.get(ch.schemaId);
  byTopic[ch.topic] = (byTopic[ch.topic] ?? 0) + 1;
  if (last[ch.topic] !== undefined && msg.logTime < last[ch.topic]) throw new Error("time backwards " + ch.topic);
  last[ch.topic] = msg.logTime;
  JSON.parse(new TextDecoder().decode(msg.data));
  if (sch.encoding !== "jsonschema") throw new Error("encoding");
  n++;
}
// stream reader: validates every record's CRC while reading the whole file in order
const stream = new McapStreamReader({ validateCrcs: true, decompressHandlers });
stream.append(new Uint8Array(await readFile(path)));
let records = 0, rec;
while ((rec = stream.nextRecord()) !== undefined) records++;
if (!stream.done()) throw new Error("stream not done");
console.log(JSON.stringify({ path, messages: n, topics: Object.keys(byTopic).length, records,
  stats: Number(reader.statistics.messageCount), metadata: reader.metadataIndexes.length,
  chunks: reader.chunkIndexes.length, counts: byTopic }));
