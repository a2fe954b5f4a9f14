// A Foxglove WebSocket client driven through stdin/stdout, for tests/test_live_view.py:
// Foxglove's own FoxgloveClient (@foxglove/ws-protocol) over the `ws` package, decoding
// with @foxglove/rosmsg + @foxglove/rosmsg2-serialization.
//
// Usage: node live_client.mjs URL SUBPROTOCOL [--deferred]   (NODE_PATH: the installed
//   packages). --deferred: connect only at the "connect" command, so that a test can start
//   the client (node and its packages loaded) before the server it connects to.
// stdin, one JSON command a line: {"op": "connect"} (with --deferred),
//   {"op": "subscribe"|"unsubscribe", "topic": T} (a topic not advertised yet is
//   subscribed when it is),
//   {"op": "advertise", "topic": T, "schemaName": S}, {"op": "send", "topic": T, "hex": H}
//   (H: the message's bytes; default 8 bytes of a CDR header and four zeros),
//   {"op": "pause"} (stop reading the socket: what the server sends stays in the TCP
//   buffers, then in its own queue for this client), {"op": "close"}, {"op": "exit"}
//   (end at once, without the closing handshake).
// stdout, one JSON event a line: open, serverInfo, advertise (channels), unadvertise
//   (topics), message (topic, timestamp as a string of ns, hex of the bytes, decoded
//   value), time (timestamp as a string of ns), status, error, close (code); done (op)
//   after each command.
import { createInterface } from 'node:readline';
import { createRequire } from 'node:module';

import { plain } from './plain.mjs';

const require = createRequire(import.meta.url);
const { FoxgloveClient } = require('@foxglove/ws-protocol');
const WebSocket = require('ws');
const { parse } = require('@foxglove/rosmsg');
const { MessageReader } = require('@foxglove/rosmsg2-serialization');

const [url, subprotocol, mode] = process.argv.slice(2);
const emit = (event) => process.stdout.write(JSON.stringify(event) + '\n');

let ws = null;
let client = null;
const channels = new Map();  // id -> {topic, reader}
const byTopic = new Map();   // topic -> id
const subscriptions = new Map();  // subscription id -> channel id
const subscriptionOf = new Map();  // topic -> subscription id
const clientChannels = new Map();  // topic -> client channel id
const pending = new Set();  // topics asked for before they were advertised

function subscribe(topic) {
  const id = client.subscribe(byTopic.get(topic));
  subscriptions.set(id, byTopic.get(topic));
  subscriptionOf.set(topic, id);
}

function connect() {
  ws = new WebSocket(url, [subprotocol]);
  ws.on('unexpected-response', (_req, res) => {
    emit({ ev: 'refused', status: res.statusCode });
    process.exit(0);
  });
  client = new FoxgloveClient({ ws });
  listen();
}

function listen() {
  client.on('open', () => emit({ ev: 'open', protocol: ws.protocol }));
  client.on('error', (e) => emit({ ev: 'error', message: String(e?.message ?? e) }));
  client.on('close', (e) => { emit({ ev: 'close', code: e?.code }); process.exit(0); });
  client.on('serverInfo', (info) => emit({ ev: 'serverInfo', capabilities: info.capabilities,
    supportedEncodings: info.supportedEncodings ?? [] }));
  client.on('status', (s) => emit({ ev: 'status', level: s.level, message: s.message }));
  client.on('advertise', (list) => {
    for (const c of list) {
      channels.set(c.id, { topic: c.topic,
        reader: new MessageReader(parse(c.schema, { ros2: true })) });
      byTopic.set(c.topic, c.id);
    }
    emit({ ev: 'advertise', channels: list.map((c) => ({ topic: c.topic, encoding: c.encoding,
      schemaName: c.schemaName, schemaEncoding: c.schemaEncoding })) });
    for (const c of list) {
      if (pending.delete(c.topic)) subscribe(c.topic);
    }
  });
  client.on('unadvertise', (ids) => {
    const topics = ids.map((id) => channels.get(id)?.topic);
    for (const id of ids) { byTopic.delete(channels.get(id)?.topic); channels.delete(id); }
    emit({ ev: 'unadvertise', topics });
  });
  client.on('time', ({ timestamp }) => emit({ ev: 'time', timestamp: timestamp.toString() }));
  client.on('message', ({ subscriptionId, timestamp, data }) => {
    const channel = channels.get(subscriptions.get(subscriptionId));
    if (channel === undefined) return;
    const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
    emit({ ev: 'message', topic: channel.topic, timestamp: timestamp.toString(),
      hex: Buffer.from(bytes).toString('hex'), value: plain(channel.reader.readMessage(bytes)) });
  });
}

if (mode !== '--deferred') connect();

const lines = createInterface({ input: process.stdin });
lines.on('line', (line) => {
  const cmd = JSON.parse(line);
  if (cmd.op === 'connect') {
    if (client === null) connect();
  } else if (cmd.op === 'subscribe') {
    if (client !== null && byTopic.has(cmd.topic)) subscribe(cmd.topic);
    else pending.add(cmd.topic);
  } else if (cmd.op === 'unsubscribe') {
    client.unsubscribe(subscriptionOf.get(cmd.topic));
  } else if (cmd.op === 'advertise') {
    clientChannels.set(cmd.topic, client.advertise({ topic: cmd.topic, encoding: 'cdr',
      schemaName: cmd.schemaName }));
  } else if (cmd.op === 'send') {
    const bytes = cmd.hex === undefined ? new Uint8Array([0, 1, 0, 0, 0, 0, 0, 0])
      : new Uint8Array(Buffer.from(cmd.hex, 'hex'));
    client.sendMessage(clientChannels.get(cmd.topic), bytes);
  } else if (cmd.op === 'pause') {
    ws._socket.pause();
  } else if (cmd.op === 'close') {
    client.close();
  } else if (cmd.op === 'exit') {
    emit({ ev: 'done', op: cmd.op });
    process.exit(0);
  }
  emit({ ev: 'done', op: cmd.op });
});
lines.on('close', () => (client === null ? process.exit(0) : client.close()));
