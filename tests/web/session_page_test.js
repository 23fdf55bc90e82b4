'use strict';
// The web view in a real browser (Debian's chromium, headless, driven by
// puppeteer-core): a session streamed at 10 Hz and opened mid-run ends with
// the page's frame counter at the frames processed and its path drawn where
// the page's own world -> pixel transform puts the trajectory's extent; a
// run with flat (textureless) frames shows one lost marker per lost frame.
//
// node session_page_test.js --server_binary=B --client_binary=B
//   --sequence=DIR --work_dir=DIR [--screenshot=OUT.png] [--screenshot_lost=OUT.png]
// Exit 0 pass, 1 fail, 77 skipped (no chromium or puppeteer-core; a failure
// when the environment variable CI is set).
const {spawn, spawnSync} = require('child_process');
const fs = require('fs');
const path = require('path');
const zlib = require('zlib');

const CHROMIUM = '/usr/bin/chromium';
const PIXEL_TOLERANCE = 3;  // line width and anti-aliasing

const args = Object.fromEntries(process.argv.slice(2).map((a) => {
  const m = a.match(/^--([^=]+)=(.*)$/);
  return m ? [m[1], m[2]] : [a, ''];
}));

function skipOrFail(why) {
  if (process.env.CI) { console.error(`FAIL (CI is set): ${why}`); process.exit(1); }
  console.log(`SKIPPED: ${why}`);
  process.exit(77);
}

let puppeteer;
try { puppeteer = require('puppeteer-core'); } catch (e) {
  skipOrFail('puppeteer-core is not installed (the CTest fixture e2e/web_npm_ci runs npm ci into build/tests/web; NODE_PATH must point at its node_modules)');
}
if (!fs.existsSync(CHROMIUM)) skipOrFail(`${CHROMIUM} is missing (scripts/setup.sh installs chromium)`);

let failures = 0;
function check(ok, what) {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`);
  if (!ok) failures++;
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
async function until(what, fn, timeoutMs) {
  const end = Date.now() + timeoutMs;
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() > end) throw new Error(`timed out waiting for ${what}`);
    await sleep(50);
  }
}

function readPort(file) {
  try { return Number(fs.readFileSync(file, 'utf8').trim()) || 0; } catch (e) { return 0; }
}

// A flat grey PNG: no texture, so the engine loses track on it.
function flatPng(width, height) {
  const crcTable = Array.from({length: 256}, (_, n) => {
    let c = n;
    for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
    return c >>> 0;
  });
  const crc = (buf) => {
    let c = 0xffffffff;
    for (const b of buf) c = crcTable[(c ^ b) & 0xff] ^ (c >>> 8);
    return (c ^ 0xffffffff) >>> 0;
  };
  const chunk = (type, body) => {
    const len = Buffer.alloc(4); len.writeUInt32BE(body.length);
    const tb = Buffer.concat([Buffer.from(type), body]);
    const c = Buffer.alloc(4); c.writeUInt32BE(crc(tb));
    return Buffer.concat([len, tb, c]);
  };
  const ihdr = Buffer.alloc(13);
  ihdr.writeUInt32BE(width, 0); ihdr.writeUInt32BE(height, 4);
  ihdr[8] = 8; ihdr[9] = 0;  // 8-bit grey
  const rows = Buffer.alloc((width + 1) * height, 128);
  for (let y = 0; y < height; y++) rows[y * (width + 1)] = 0;
  return Buffer.concat([Buffer.from([137, 80, 78, 71, 13, 10, 26, 10]), chunk('IHDR', ihdr),
                        chunk('IDAT', zlib.deflateSync(rows)), chunk('IEND', Buffer.alloc(0))]);
}

// A copy of `source` whose frames [first, first + count) are flat.
function withFlatFrames(sourceDir, dir, first, count) {
  const source = path.resolve(sourceDir);
  fs.rmSync(dir, {recursive: true, force: true});
  for (const cam of ['image_0', 'image_1']) {
    fs.mkdirSync(path.join(dir, cam), {recursive: true});
    for (const name of fs.readdirSync(path.join(source, cam)).sort()) {
      const index = Number(name.slice(0, 6));
      const out = path.join(dir, cam, name);
      if (index >= first && index < first + count) {
        fs.writeFileSync(out, flatPng(1241, 376));
      } else {
        fs.symlinkSync(path.join(source, cam, name), out);
      }
    }
  }
  for (const f of ['calib.txt', 'times.txt']) fs.copyFileSync(path.join(source, f), path.join(dir, f));
}

// Once more on a network error: Node may reuse a kept-alive connection
// just as the server closes it for idleness.
async function api(base, p) {
  let r;
  try { r = await fetch(base + p); } catch (e) { r = await fetch(base + p); }
  return r.json();
}

// The bounding box of path-coloured pixels in a PNG, decoded by the browser
// on a blank page (the server's pages forbid data: images).
async function pathPixelBox(browser, png) {
  const page = await browser.newPage();
  const box = await page.evaluate(async (b64) => {
    const img = new Image();
    img.src = `data:image/png;base64,${b64}`;
    await img.decode();
    const c = document.createElement('canvas');
    c.width = img.width; c.height = img.height;
    const ctx = c.getContext('2d');
    ctx.drawImage(img, 0, 0);
    const d = ctx.getImageData(0, 0, c.width, c.height).data;
    let minX = Infinity, maxX = -Infinity, minY = Infinity, maxY = -Infinity, n = 0;
    for (let y = 0; y < c.height; y++) {
      for (let x = 0; x < c.width; x++) {
        const i = 4 * (y * c.width + x), r = d[i], g = d[i + 1], b = d[i + 2];
        // rgb(0, 120, 255) and its darker blends; not grid grey, red or orange
        if (b > 200 && r < 100 && g > 60 && g < 190) {
          n++; minX = Math.min(minX, x); maxX = Math.max(maxX, x);
          minY = Math.min(minY, y); maxY = Math.max(maxY, y);
        }
      }
    }
    return {minX, maxX, minY, maxY, n};
  }, png.toString('base64'));
  await page.close();
  return box;
}

async function liveRun(ctx) {
  const {browser, base, grpc, work} = ctx;
  const client = spawn(args.client_binary, ['stream', `--server=${grpc}`, `--sequence=${args.sequence}`,
    '--rate_hz=10', '--keep_session', `--label=${path.basename(args.sequence)}`], {stdio: ['ignore', 'pipe', 'pipe']});
  const done = new Promise((r) => client.on('exit', r));
  const sessions = await until('the session', async () => {
    const s = (await api(base, '/api/sessions')).sessions || [];
    return s.length && Number(s[0].framesProcessed) >= 3 ? s : null;
  }, 20000);
  const id = sessions[0].sessionId;
  const page = await browser.newPage();
  await page.setViewport({width: 1280, height: 1000});
  await page.goto(`${base}/sessions/${id}`);
  check(await done === 0, 'vo_client stream --rate_hz=10 exits 0');
  const processed = Number((await api(base, '/api/sessions')).sessions[0].framesProcessed);
  await until('the frame counter', async () =>
    Number(await page.$eval('#frames', (e) => e.textContent)) === processed, 20000).catch(() => {});
  const shown = Number(await page.$eval('#frames', (e) => e.textContent));
  const frames = fs.readFileSync(path.join(args.sequence, 'times.txt'), 'utf8').trim().split('\n').length;
  check(shown === processed && processed === frames,
        `frame counter ${shown} = frames processed ${processed} (${frames} in the sequence)`);
  await sleep(300);  // one more animation frame after the last pose
  const expected = await page.evaluate(() => {
    const e = window.voView.extent(), t = window.voView.top;
    const [x0, y0] = t.toPixel(e.minU, e.maxV), [x1, y1] = t.toPixel(e.maxU, e.minV);
    return {minX: x0, maxX: x1, minY: y0, maxY: y1};
  });
  const traj = (await api(base, `/api/sessions/${id}/trajectory`)).poses;
  check(traj.length === processed, `trajectory has ${traj.length} poses`);
  const topCanvas = await page.$('#top');
  const box = await pathPixelBox(browser, await topCanvas.screenshot());
  for (const k of ['minX', 'maxX', 'minY', 'maxY']) {
    check(Math.abs(box[k] - expected[k]) <= PIXEL_TOLERANCE,
          `drawn path ${k} ${box[k]} vs transform of the trajectory's extent ${expected[k].toFixed(1)}`);
  }
  if (args.screenshot) await page.screenshot({path: args.screenshot, fullPage: true});
  await page.close();
}

// 10,000 more poses (a copy of the last one, moved along a circle) through
// the page's own pose path: one redraw of everything stays quick.
async function longSessionStaysUsable(page, have) {
  const ms = await page.evaluate((have) => {
    const v = window.voView;
    const last = v.data.frame[v.data.frame.length - 1];
    for (let i = 1; i <= 10000; i++) {
      const a = i / 1000;
      v.addPose({frameIndex: String(last + i), state: 'TRACKING_STATE_TRACKING',
                 worldFromCam: {translation: {x: 200 * Math.sin(a), y: 0, z: 200 * (1 - Math.cos(a))},
                                rotation: {w: 1, x: 0, y: 0, z: 0}},
                 stats: {numInliers: 300, numTemporalMatches: 400, reprojectionRmsePx: 0.3},
                 timings: {totalMs: 20}});
    }
    const t0 = performance.now();
    v.render();
    return performance.now() - t0;
  }, have);
  const frames = await page.evaluate(() => window.voView.frames);
  check(frames === have + 10000, `page holds ${frames} frames`);
  check(ms < 150, `one redraw at ${frames} frames takes ${ms.toFixed(1)} ms (< 150)`);
}

// The sessions list shows the session live and a click opens its page.
async function listPage(ctx, label) {
  const page = await ctx.browser.newPage();
  await page.goto(`${ctx.base}/`);
  await until('the session row', () => page.evaluate((label) =>
    [...document.querySelectorAll('#sessions tr')].some((r) => r.cells[0].textContent === label),
  label), 10000);
  const row = await page.evaluate((label) => {
    const r = [...document.querySelectorAll('#sessions tr')].find((x) => x.cells[0].textContent === label);
    return {frames: Number(r.cells[2].textContent), id: r.dataset.id};
  }, label);
  check(row.frames > 0, `the list shows ${row.frames} frames for '${label}'`);
  await Promise.all([page.waitForNavigation(),
                     page.evaluate((id) => document.querySelector(`tr[data-id="${id}"]`).click(), row.id)]);
  check(page.url().endsWith(`/sessions/${row.id}`), `a click opens ${page.url()}`);
  await page.close();
}

async function lostRun(ctx) {
  const {browser, base, grpc, work} = ctx;
  const seq = path.join(work, 'flat_sequence');
  withFlatFrames(args.sequence, seq, 12, 4);
  const r = spawnSync(args.client_binary, ['stream', `--server=${grpc}`, `--sequence=${seq}`,
    '--preload', '--keep_session', '--label=flat frames'], {encoding: 'utf8'});
  check(r.status === 0, 'vo_client stream of the flat-frame copy exits 0');
  const s = (await api(base, '/api/sessions')).sessions.find((x) => x.label === 'flat frames');
  const poses = (await api(base, `/api/sessions/${s.sessionId}/trajectory`)).poses;
  const lost = poses.filter((p) => p.state === 'TRACKING_STATE_LOST').length;
  const page = await browser.newPage();
  await page.setViewport({width: 1280, height: 1000});
  await page.goto(`${base}/sessions/${s.sessionId}`);
  await until('all poses on the page', () =>
    page.evaluate((n) => window.voView && window.voView.frames === n, poses.length), 20000);
  await sleep(200);
  const markers = await page.evaluate(() => window.voView.lostMarkers);
  const label = Number(await page.$eval('#lost', (e) => e.textContent));
  check(lost >= 4, `flat frames are lost: ${lost} lost frames`);
  check(markers === lost && label === lost, `lost markers ${markers}, counter ${label} = lost frames ${lost}`);
  if (args.screenshot_lost) await page.screenshot({path: args.screenshot_lost, fullPage: true});
  await longSessionStaysUsable(page, poses.length);
  await page.close();
}

async function main() {
  const work = args.work_dir;
  fs.rmSync(work, {recursive: true, force: true});
  fs.mkdirSync(work, {recursive: true});
  const portFile = path.join(work, 'port'), httpFile = path.join(work, 'http_port');
  const log = fs.openSync(path.join(work, 'server.log'), 'w');
  const server = spawn(args.server_binary, ['--listen=127.0.0.1:0', `--port_file=${portFile}`,
    '--http_listen=127.0.0.1:0', `--http_port_file=${httpFile}`], {stdio: ['ignore', log, log]});
  let browser;
  try {
    await until('vo_server', () => readPort(portFile), 20000);
    const ctx = {work, grpc: `127.0.0.1:${readPort(portFile)}`,
                 base: `http://127.0.0.1:${readPort(httpFile)}`};
    ctx.browser = browser = await puppeteer.launch({executablePath: CHROMIUM, headless: 'new',
      args: ['--no-sandbox', '--disable-gpu']});
    await liveRun(ctx);
    await lostRun(ctx);
    await listPage(ctx, 'flat frames');
  } catch (e) {
    check(false, `error: ${e.stack || e}`);
  } finally {
    if (browser) await browser.close();
    server.kill('SIGTERM');
  }
  console.log(failures ? `${failures} check(s) failed` : 'all checks passed');
  process.exit(failures ? 1 : 0);
}
main();
