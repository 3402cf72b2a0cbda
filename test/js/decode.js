// Decode every channel and every message of an MCAP file with Foxglove's own code:
// @mcap/core's indexed reader (what Foxglove uses to open a local file), @foxglove/rosmsg's
// parse(text, {ros2: true}) for each channel's ros2msg schema, and
// @foxglove/rosmsg2-serialization's MessageReader for each CDR message.
//
//   node test/js/decode.js FILE.mcap [TOPIC ...]
//
// Prints one JSON object: the header, the metadata record names, per channel its schema,
// whether the schema parsed (or the parser's error), how many messages it has and how many
// decoded, and the first and last decoded message of each topic (or of the TOPICs given).
"use strict";

const fs = require("fs/promises");
const { McapIndexedReader } = require("@mcap/core");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const zstd = require("@foxglove/wasm-zstd");
const lz4 = require("@foxglove/wasm-lz4");

function plain(value) {
  // JSON-friendly copy: bigints as strings, typed arrays as arrays
  if (typeof value === "bigint") return value.toString();
  if (ArrayBuffer.isView(value)) return Array.from(value, plain);
  if (Array.isArray(value)) return value.map(plain);
  if (value && typeof value === "object") {
    const out = {};
    for (const [k, v] of Object.entries(value)) out[k] = plain(v);
    return out;
  }
  return value;
}

async function main() {
  const [path, ...sampleTopics] = process.argv.slice(2);
  if (!path) {
    console.error("usage: node decode.js FILE.mcap [TOPIC ...]");
    process.exit(2);
  }
  await zstd.isLoaded;
  await lz4.isLoaded;
  const handle = await fs.open(path, "r");
  const size = (await handle.stat()).size;
  const readable = {
    size: async () => BigInt(size),
    read: async (offset, length) => {
      const buf = new Uint8Array(Number(length));
      await handle.read(buf, 0, Number(length), Number(offset));
      return buf;
    },
  };
  const reader = await McapIndexedReader.Initialize({
    readable,
    decompressHandlers: {
      zstd: (buffer, decompressedSize) => new Uint8Array(zstd.decompress(buffer, Number(decompressedSize))),
      lz4: (buffer, decompressedSize) => new Uint8Array(lz4(buffer, Number(decompressedSize))),
    },
  });

  const text = new TextDecoder();
  const channels = {};
  const readers = new Map();
  for (const channel of reader.channelsById.values()) {
    const schema = reader.schemasById.get(channel.schemaId);
    const entry = {
      schema: schema ? schema.name : null,
      schema_encoding: schema ? schema.encoding : null,
      message_encoding: channel.messageEncoding,
      metadata: Object.fromEntries(channel.metadata),
      parsed: false,
      error: null,
      messages: 0,
      decoded: 0,
      errors: [],
    };
    try {
      const definitions = parse(text.decode(schema.data), { ros2: true });
      readers.set(channel.id, new MessageReader(definitions));
      entry.parsed = true;
    } catch (err) {
      entry.error = String(err && err.message ? err.message : err);
    }
    channels[channel.topic] = entry;
  }

  const samples = {};
  let total = 0;
  let decoded = 0;
  for await (const message of reader.readMessages()) {
    total += 1;
    const channel = reader.channelsById.get(message.channelId);
    const entry = channels[channel.topic];
    entry.messages += 1;
    const messageReader = readers.get(channel.id);
    if (!messageReader) continue;
    try {
      const value = messageReader.readMessage(message.data);
      entry.decoded += 1;
      decoded += 1;
      if (sampleTopics.length === 0 || sampleTopics.includes(channel.topic)) {
        const s = (samples[channel.topic] ??= { first: null, last: null });
        const record = { log_time: message.logTime.toString(), publish_time: message.publishTime.toString(),
                         message: plain(value) };
        if (s.first === null) s.first = record;
        s.last = record;
      }
    } catch (err) {
      if (entry.errors.length < 3) entry.errors.push(String(err && err.message ? err.message : err));
    }
  }

  const metadata = {};  // name -> every record of that name, in file order
  for await (const record of reader.readMetadata()) {
    (metadata[record.name] ??= []).push(Object.fromEntries(record.metadata));
  }
  await handle.close();
  process.stdout.write(JSON.stringify({
    profile: reader.header.profile,
    library: reader.header.library,
    statistics_messages: reader.statistics ? reader.statistics.messageCount.toString() : null,
    total,
    decoded,
    channels,
    metadata,
    samples,
  }) + "\n");
}

main().catch((err) => {
  console.error(`decode.js: ${err && err.stack ? err.stack : err}`);
  process.exit(1);
});
