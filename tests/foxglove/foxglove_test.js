'use strict';
// The official Foxglove WebSocket client (@foxglove/ws-protocol over `ws`)
// against vo_server --foxglove_listen, every server on 127.0.0.1.
//
//   node foxglove_test.js stream|auth --server_binary=B --client_binary=C
//     --python=P --python_site=DIR --sequence=DIR --work_dir=DIR
//
// stream: a viewer subscribed before `vo_client stream` receives every pose
// of the run, equal to GetTrajectory's to 1e-9, plus /tf, /stats and /path;
// the advertised schemas compile as JSON Schema and every message obeys its
// schema; closing the session unadvertises its channels.
// auth: with --auth_tokens_file no token is refused (401), another
// principal's sessions are not advertised, and --foxglove_max_clients holds.

const assert = require('node:assert/strict');
const { spawn, execFile } = require('node:child_process');
const fs = require('node:fs');
const path = require('node:path');
const WebSocket = require('ws');
const Ajv = require('ajv');
const { FoxgloveClient } = require('@foxglove/ws-protocol');

const kTolerance = 1e-9;
const kTimeoutMs = 60000;

function parseArgs(argv) {
  const args = { mode: argv[0] };
  for (const a of argv.slice(1)) {
    const m = /^--([a-z_]+)=(.*)$/.exec(a);
    if (!m) throw new Error(`bad argument ${a}`);
    args[m[1]] = m[2];
  }
  return args;
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

async function waitFor(what, predicate, timeoutMs = kTimeoutMs) {
  const start = Date.now();
  while (!predicate()) {
    if (Date.now() - start > timeoutMs) throw new Error(`timed out waiting for ${what}`);
    await sleep(20);
  }
}

function run(binary, args, env) {
  return new Promise((resolve, reject) => {
    execFile(binary, args, { env: { ...process.env, ...env }, maxBuffer: 64 << 20 },
      (error, stdout, stderr) => {
        if (error) reject(new Error(`${path.basename(binary)} failed: ${error.message}\n${stderr}`));
        else resolve(stdout);
      });
  });
}

async function startServer(args, dir, extra) {
  fs.rmSync(dir, { recursive: true, force: true });
  fs.mkdirSync(dir, { recursive: true });
  const portFile = path.join(dir, 'port');
  const foxFile = path.join(dir, 'foxglove_port');
  const log = fs.openSync(path.join(dir, 'server.log'), 'w');
  const proc = spawn(args.server_binary, [
    '--listen=127.0.0.1:0', `--port_file=${portFile}`, '--foxglove_listen=127.0.0.1:0',
    `--foxglove_port_file=${foxFile}`, '--workers=2', ...extra,
  ], { stdio: ['ignore', log, log] });
  let exited = false;
  proc.on('exit', () => { exited = true; });
  await waitFor('the server port file', () => exited || fs.existsSync(portFile), 30000);
  assert.ok(!exited, `vo_server exited; see ${dir}/server.log`);
  const read = (f) => parseInt(fs.readFileSync(f, 'utf8'), 10);
  return {
    grpc: `127.0.0.1:${read(portFile)}`,
    foxPort: read(foxFile),
    stop: async () => {
      if (exited) return;
      proc.kill('SIGTERM');
      await waitFor('the server to exit', () => exited, 30000);
    },
  };
}

// A viewer: the official client plus everything it has seen.
function connect(port, { token, header } = {}) {
  const url = `ws://127.0.0.1:${port}/` + (token && !header ? `?token=${encodeURIComponent(token)}` : '');
  const headers = token && header ? { Authorization: `Bearer ${token}` } : {};
  const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL], { headers });
  const viewer = {
    ws, client: new FoxgloveClient({ ws }), channels: new Map(), unadvertised: [],
    byChannel: new Map(), serverInfo: null, closed: false, errors: [],
  };
  viewer.client.on('serverInfo', (info) => { viewer.serverInfo = info; });
  viewer.client.on('advertise', (channels) => {
    for (const c of channels) viewer.channels.set(c.id, c);
  });
  viewer.client.on('unadvertise', (ids) => viewer.unadvertised.push(...ids));
  viewer.client.on('error', (e) => viewer.errors.push(e));
  viewer.statuses = [];
  viewer.client.on('status', (status) => viewer.statuses.push(status));
  viewer.client.on('close', () => { viewer.closed = true; });
  viewer.subscriptions = new Map();  // subscription id -> channel id
  viewer.client.on('message', ({ subscriptionId, timestamp, data }) => {
    const channelId = viewer.subscriptions.get(subscriptionId);
    const text = new TextDecoder().decode(data);
    if (!viewer.byChannel.has(channelId)) viewer.byChannel.set(channelId, []);
    viewer.byChannel.get(channelId).push({ logTime: timestamp, message: JSON.parse(text) });
  });
  viewer.subscribe = (channelId) => {
    viewer.subscriptions.set(viewer.client.subscribe(channelId), channelId);
  };
  viewer.topic = (suffix) => [...viewer.channels.values()].find((c) => c.topic.endsWith(suffix));
  viewer.received = (channel) => (channel ? viewer.byChannel.get(channel.id) || [] : []);
  return viewer;
}

// The HTTP status of a refused upgrade (0 if it was accepted).
function upgradeStatus(port, options) {
  return new Promise((resolve) => {
    const ws = new WebSocket(`ws://127.0.0.1:${port}/${options.query || ''}`, options.protocols ||
      [FoxgloveClient.SUPPORTED_SUBPROTOCOL], { headers: options.headers || {} });
    ws.on('unexpected-response', (_req, res) => resolve(res.statusCode));
    ws.on('open', () => { ws.close(); resolve(0); });
    ws.on('error', () => {});
  });
}

function checkSchemas(viewer) {
  const ajv = new Ajv({ strict: false });
  const validators = new Map();
  for (const c of viewer.channels.values()) {
    assert.equal(c.encoding, 'json', `${c.topic} encoding`);
    assert.equal(c.schemaEncoding, 'jsonschema', `${c.topic} schemaEncoding`);
    const schema = JSON.parse(c.schema);
    assert.equal(schema.type, 'object', `${c.topic} schema type`);
    assert.equal(typeof schema.properties, 'object', `${c.topic} schema properties`);
    validators.set(c.id, ajv.compile(schema));
  }
  let checked = 0;
  for (const [channelId, messages] of viewer.byChannel) {
    for (const { message } of messages) {
      const validate = validators.get(channelId);
      assert.ok(validate(message), `message on ${channelId}: ${ajv.errorsText(validate.errors)}`);
      ++checked;
    }
  }
  return { schemas: validators.size, checked };
}

function maxPoseError(received, expected) {
  let worst = 0;
  for (let i = 0; i < expected.length; ++i) {
    const { position: p, orientation: q } = received[i].message.pose;
    const e = expected[i];
    const got = [p.x, p.y, p.z, q.x, q.y, q.z, q.w];
    const want = [...e.t, ...e.q];
    for (let k = 0; k < 7; ++k) worst = Math.max(worst, Math.abs(got[k] - want[k]));
    const ns = BigInt(received[i].message.timestamp.sec) * 1000000000n +
      BigInt(received[i].message.timestamp.nsec);
    assert.equal(ns, BigInt(e.timestamp_ns), `frame ${e.frame_index} timestamp`);
    assert.equal(received[i].logTime, BigInt(e.timestamp_ns), `frame ${e.frame_index} log time`);
  }
  return worst;
}

async function trajectory(args, server, tokenFile) {
  const extra = tokenFile ? [tokenFile] : [];
  const out = await run(args.python, [path.join(__dirname, 'trajectory.py'), server.grpc, 'dump',
    ...extra], { PYTHONPATH: args.python_site });
  return JSON.parse(out);
}

async function testStream(args) {
  const server = await startServer(args, path.join(args.work_dir, 'stream'), []);
  try {
    const viewer = connect(server.foxPort);
    await waitFor('serverInfo and /tf', () => viewer.serverInfo && viewer.topic('/tf'));
    viewer.subscribe(viewer.topic('/tf').id);
    const stream = run(args.client_binary, ['stream', `--server=${server.grpc}`,
      `--sequence=${args.sequence}`, '--keep_session']);
    // A viewer whose socket reads nothing must not hold up tracking.
    const stalled = connect(server.foxPort);
    await waitFor('the stalled viewer', () => stalled.topic('/tf'));
    stalled.subscribe(stalled.topic('/tf').id);
    stalled.ws._socket.pause();
    await waitFor('the session channels', () => viewer.topic('/pose'));
    await stream;
    // Subscribed after the run (and after /tf moved on): each subscription
    // replays the session from its first pose.
    for (const suffix of ['/pose', '/path', '/stats']) viewer.subscribe(viewer.topic(suffix).id);
    const [session] = await trajectory(args, server);
    const expected = session.poses;
    assert.ok(expected.length >= 10, `trajectory has ${expected.length} poses`);
    const pose = viewer.topic('/pose');
    await waitFor('every pose', () => viewer.received(pose).length >= expected.length);
    await waitFor('the whole path', () => viewer.received(viewer.topic('/path')).some(
      (m) => m.message.poses.length === expected.length));
    const poses = viewer.received(pose);
    assert.equal(poses.length, expected.length, 'poses received');
    const worst = maxPoseError(poses, expected);
    assert.ok(worst <= kTolerance, `largest pose difference ${worst}`);
    assert.equal(viewer.received(viewer.topic('/stats')).length, expected.length, 'stats');
    const tf = viewer.received(viewer.topic('/tf'));
    assert.equal(tf.length, expected.length, 'tf messages');
    assert.ok(tf.every((m) => m.message.parent_frame_id === 'world'), 'tf parent');
    const paths = viewer.received(viewer.topic('/path')).length;
    stalled.ws._socket.resume();
    await waitFor('the stalled viewer to catch up',
      () => stalled.received(stalled.topic('/tf')).length >= expected.length);
    const lastTf = stalled.received(stalled.topic('/tf')).at(-1).logTime;
    assert.equal(lastTf, BigInt(expected.at(-1).timestamp_ns), 'the stalled viewer ends at the newest pose');
    const { schemas, checked } = checkSchemas(viewer);
    await run(args.python, [path.join(__dirname, 'trajectory.py'), server.grpc, 'close'],
      { PYTHONPATH: args.python_site });
    await waitFor('the unadvertise', () => viewer.unadvertised.includes(pose.id), 5000);
    assert.equal(viewer.errors.length, 0, `client errors: ${viewer.errors}`);
    console.log(`stream: ${poses.length}/${expected.length} poses, largest difference ` +
      `${worst.toExponential(2)} (<= ${kTolerance}), ${tf.length} tf, ${paths} path messages, ` +
      `${schemas} schemas compiled, ${checked} messages valid, a stalled viewer caught up with ` +
      `${stalled.received(stalled.topic('/tf')).length} tf, unadvertised on close`);
    viewer.client.close();
    stalled.client.close();
  } finally {
    await server.stop();
  }
}

async function testAuth(args) {
  const dir = path.join(args.work_dir, 'auth');
  const tokens = { alice: 'alice-token-0123456789abcdef', bob: 'bob-token-0123456789abcdef' };
  const server = await startServer(args, dir, [
    `--auth_tokens_file=${path.join(args.work_dir, 'tokens.txt')}`, '--foxglove_max_clients=2']);
  try {
    assert.equal(await upgradeStatus(server.foxPort, {}), 401, 'no token');
    assert.equal(await upgradeStatus(server.foxPort, { query: '?token=wrong-token-0123456789' }), 401,
      'unknown token');
    assert.equal(await upgradeStatus(server.foxPort, { protocols: ['other'],
      headers: { Authorization: `Bearer ${tokens.alice}` } }), 400, 'wrong subprotocol');
    const aliceFile = path.join(args.work_dir, 'alice.token');
    fs.writeFileSync(aliceFile, `${tokens.alice}\n`);
    await run(args.client_binary, ['stream', `--server=${server.grpc}`,
      `--sequence=${args.sequence}`, '--keep_session', `--auth_token_file=${aliceFile}`]);
    const bob = connect(server.foxPort, { token: tokens.bob });
    const alice = connect(server.foxPort, { token: tokens.alice, header: true });
    await waitFor("alice's session", () => alice.topic('/pose'));
    // Longer than the registry poll, so a session bob could see would be advertised by now.
    await sleep(1500);
    const bobTopics = [...bob.channels.values()].map((c) => c.topic);
    assert.deepEqual(bobTopics, ['/tf'], "bob's channels");
    const aliceTopics = [...alice.channels.values()].map((c) => c.topic).filter((t) => t.startsWith('/vo/'));
    assert.equal(aliceTopics.length, 3, "alice's session channels");
    assert.equal(await upgradeStatus(server.foxPort, { query: `?token=${tokens.alice}` }), 503,
      'a third client beyond --foxglove_max_clients=2');
    // Hostile client messages: each gets a status back and the viewer stays connected.
    for (const bad of ['not json', JSON.stringify({ op: 'advertise', channels: [] }),
      JSON.stringify({ op: 'subscribe', subscriptions: [{ id: 1, channelId: 999999 }] })]) {
      alice.ws.send(bad);
    }
    alice.ws.send(new Uint8Array([1, 2, 3]));
    await waitFor('four status messages', () => alice.statuses.length >= 4, 5000);
    assert.deepEqual(alice.statuses.map((m) => m.level), [2, 1, 1, 2], 'status levels');
    alice.subscribe(alice.topic('/pose').id);
    await waitFor('poses after the bad messages', () => alice.received(alice.topic('/pose')).length >= 30);
    assert.ok(!alice.closed, 'alice is still connected');
    console.log(`auth: no token 401, unknown token 401, wrong subprotocol 400, other principal ` +
      `sees ${bobTopics.length} channel (/tf), owner sees ${aliceTopics.length} session channels, ` +
      `client 3 of 2 refused 503, 4 bad client messages answered with status and the viewer ` +
      `went on (${alice.received(alice.topic('/pose')).length} poses)`);
    bob.client.close();
    alice.client.close();
  } finally {
    await server.stop();
  }
}

async function main() {
  const args = parseArgs(process.argv.slice(2));
  fs.mkdirSync(args.work_dir, { recursive: true });
  fs.writeFileSync(path.join(args.work_dir, 'tokens.txt'),
    'alice alice-token-0123456789abcdef\nbob bob-token-0123456789abcdef\n');
  if (args.mode === 'stream') {
    try {
      await run(args.python, ['-c', 'import stereo_vo'], { PYTHONPATH: args.python_site });
    } catch (e) {
      if (process.env.CI) throw e;
      console.log(`SKIPPED: the stereo_vo Python package does not import (${args.python_site})`);
      process.exit(77);
    }
    await testStream(args);
  }
  else if (args.mode === 'auth') await testAuth(args);
  else throw new Error(`unknown mode ${args.mode}`);
}

main().then(() => process.exit(0), (e) => {
  console.error(`FAILED: ${e.stack || e}`);
  process.exit(1);
});
