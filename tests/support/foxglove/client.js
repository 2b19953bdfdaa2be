// A client of Foxglove's WebSocket protocol, as Foxglove is one: @foxglove/ws-protocol's FoxgloveClient over `ws`,
// each channel's ros2msg schema parsed by @foxglove/rosmsg, its CDR messages decoded by @foxglove/rosmsg2-serialization.
//
//   node client.js URL OUT.jsonl [--topics /records,/plant] [--timeout S] [--vanish-after S]
//
// Connects to URL (retrying until the server is up), subscribes to the topics, writes one JSON line per message
// received ({topic, log_time, message}; 64-bit integers as numbers, NaN as null) until the server closes or the
// timeout. --vanish-after: drop the TCP connection without a close handshake after S seconds of messages, as a
// client whose machine went away does.
"use strict";
const fs = require("fs");
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");
const { WebSocket } = require("ws");

const [url, outPath, ...rest] = process.argv.slice(2);
const opt = (name, dflt) => {
  const i = rest.indexOf(name);
  return i >= 0 ? rest[i + 1] : dflt;
};
const topics = new Set(opt("--topics", "/records,/plant,/drive/events").split(","));
const timeout = Number(opt("--timeout", "120")) * 1000;
const vanishAfter = opt("--vanish-after", null);
const out = fs.openSync(outPath, "w");
const started = Date.now();
let connected = false;

function plain(value) {
  if (typeof value === "bigint") return Number(value);
  if (typeof value === "number") return Number.isFinite(value) ? value : null;
  if (ArrayBuffer.isView(value) || Array.isArray(value)) return Array.from(value, plain);
  if (value && typeof value === "object") {
    const o = {};
    for (const [k, v] of Object.entries(value)) o[k] = plain(v);
    return o;
  }
  return value;
}

function connect() {
  // foxglove-sdk's servers speak the protocol under the name foxglove.sdk.v1 (Foxglove offers both names)
  const ws = new WebSocket(url, ["foxglove.sdk.v1", FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  const client = new FoxgloveClient({ ws });
  const readers = new Map();
  let first = null;
  client.on("open", () => {
    connected = true;
    process.stderr.write(`client: connected to ${url}\n`);
  });
  client.on("advertise", (channels) => {
    for (const ch of channels) {
      if (!topics.has(ch.topic)) continue;
      if (ch.encoding !== "cdr" || ch.schemaEncoding !== "ros2msg") {
        process.stderr.write(`client: ${ch.topic}: unexpected encoding ${ch.encoding}/${ch.schemaEncoding}\n`);
        continue;
      }
      const reader = new MessageReader(parse(ch.schema, { ros2: true }));
      readers.set(client.subscribe(ch.id), { topic: ch.topic, reader });
    }
  });
  client.on("message", ({ subscriptionId, timestamp, data }) => {
    const sub = readers.get(subscriptionId);
    if (!sub) return;
    const message = plain(sub.reader.readMessage(data));
    fs.writeSync(out, JSON.stringify({ topic: sub.topic, log_time: String(timestamp), message }) + "\n");
    if (first === null) {
      first = Date.now();
      if (vanishAfter !== null) {
        setTimeout(() => {
          process.stderr.write("client: vanishing\n");
          ws._socket.destroy(); // no close frame: the peer finds out from the dead TCP connection
          fs.closeSync(out);
          process.exit(0);
        }, Number(vanishAfter) * 1000);
      }
    }
  });
  client.on("error", () => {});
  client.on("close", () => {
    if (!connected) {
      if (Date.now() - started < timeout) setTimeout(connect, 100);
      else finish(2, "never connected");
      return;
    }
    finish(0, "server closed");
  });
}

function finish(code, why) {
  process.stderr.write(`client: ${why}\n`);
  fs.closeSync(out);
  process.exit(code);
}

setTimeout(() => finish(connected ? 0 : 2, "timeout"), timeout);
connect();
