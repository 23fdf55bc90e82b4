'use strict';
// Load for scripts/bench-foxglove.sh: COUNT official Foxglove clients that
// subscribe to every channel advertised (sessions created later included)
// and count what they receive. On SIGTERM prints {"clients":N,"messages":M}.
//
//   NODE_PATH=... node viewers.js PORT COUNT

const WebSocket = require('ws');
const { FoxgloveClient } = require('@foxglove/ws-protocol');

const [port, count] = process.argv.slice(2).map(Number);
let messages = 0;
let open = 0;
for (let i = 0; i < count; ++i) {
  const ws = new WebSocket(`ws://127.0.0.1:${port}/`, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  const client = new FoxgloveClient({ ws });
  client.on('open', () => { ++open; });
  client.on('advertise', (channels) => channels.forEach((c) => client.subscribe(c.id)));
  client.on('message', () => { ++messages; });
  client.on('error', () => {});
}
process.on('SIGTERM', () => {
  console.log(JSON.stringify({ clients: open, messages }));
  process.exit(0);
});
