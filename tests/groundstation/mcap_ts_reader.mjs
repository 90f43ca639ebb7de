// Reads an MCAP file with the TypeScript reader @mcap/core, in indexed and streaming mode,
// and prints what it found as one JSON line: an independent reader checking our files.
//   node mcap_ts_reader.mjs MODULE_DIR FILE.mcap
// MODULE_DIR is the node_modules directory the test installed @mcap/core into.
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
import path from "node:path";
import zlib from "node:zlib";

const [moduleDir, file] = process.argv.slice(2);
const require = createRequire(path.join(moduleDir, "package.json"));
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");

const decompressHandlers = {};
if (typeof zlib.zstdDecompressSync === "function") {
  decompressHandlers.zstd = (buffer) => new Uint8Array(zlib.zstdDecompressSync(buffer));
} else {
  try {
    const zstd = require("@foxglove/wasm-zstd");
    await zstd.isLoaded;
    decompressHandlers.zstd = (buffer, size) => zstd.decompress(buffer, Number(size));
  } catch {
    // No zstd here: a zstd-compressed chunk will make the reader throw, and the test fail.
  }
}
try {
  const lz4 = require("lz4js");
  // MCAP's lz4 chunks are LZ4 frames.
  decompressHandlers.lz4 = (buffer) => new Uint8Array(lz4.decompress(buffer));
} catch {}

const bytes = new Uint8Array(readFileSync(file));

function countByTopic(messages, channels) {
  const counts = {};
  for (const m of messages) {
    const topic = channels.get(m.channelId).topic;
    counts[topic] = (counts[topic] ?? 0) + 1;
  }
  return counts;
}

const result = { indexed: null, stream: null };

try {
  const readable = {
    size: async () => BigInt(bytes.length),
    read: async (offset, size) => bytes.subarray(Number(offset), Number(offset + size)),
  };
  const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  const messages = [];
  for await (const message of reader.readMessages()) {
    JSON.parse(new TextDecoder().decode(message.data));
    messages.push(message);
  }
  const schemas = [...reader.schemasById.values()].map((s) => ({
    name: s.name,
    encoding: s.encoding,
  }));
  const channels = [...reader.channelsById.values()].map((c) => ({
    topic: c.topic,
    messageEncoding: c.messageEncoding,
    schema: reader.schemasById.get(c.schemaId)?.name ?? null,
  }));
  result.indexed = {
    messages: messages.length,
    byTopic: countByTopic(messages, reader.channelsById),
    channels,
    schemas,
  };
} catch (error) {
  result.indexed = { error: String(error) };
}

try {
  const reader = new McapStreamReader({ decompressHandlers });
  reader.append(bytes);
  const channels = new Map();
  const messages = [];
  for (let record; (record = reader.nextRecord()); ) {
    if (record.type === "Channel") channels.set(record.id, record);
    if (record.type === "Message") messages.push(record);
  }
  result.stream = {
    messages: messages.length,
    byTopic: countByTopic(messages, channels),
    done: reader.done(),
  };
} catch (error) {
  result.stream = { error: String(error) };
}

console.log(JSON.stringify(result));
