'use strict';
// One session, live: the stored poses first (GetTrajectoryResponse JSON),
// then the event stream (one PoseUpdate per event) from the next frame on.
// Every frame is kept; drawing is decimated and happens at most once per
// animation frame, so the page stays responsive at 10,000 frames.
(function () {
  const id = decodeURIComponent(location.pathname.split('/')[2] || '');
  const base = `/api/sessions/${encodeURIComponent(id)}`;
  const data = {frame: [], x: [], z: [], dist: [], height: [], inliers: [], temporal: [],
                rmse: [], trackMs: [], lostFrames: [], lostAt: [], last: -1, state: '-',
                forward: [0, 1]};
  const topCanvas = document.getElementById('top');
  const sideCanvas = document.getElementById('side');
  const top = new Plot.View(), side = new Plot.View();
  const follow = document.getElementById('follow');
  let manual = false;  // the user panned or zoomed: stop fitting the view
  let dirty = true;

  // What the browser test reads: the world -> pixel transforms and counts.
  window.voView = {top, side, data, frames: 0, lostMarkers: 0, ready: false,
                   extent: () => extentOf(data.x, data.z),
                   addPose: (p) => addPose(p), render: () => render()};

  function extentOf(us, vs) {
    const e = {minU: Infinity, maxU: -Infinity, minV: Infinity, maxV: -Infinity};
    for (let i = 0; i < us.length; ++i) {
      e.minU = Math.min(e.minU, us[i]); e.maxU = Math.max(e.maxU, us[i]);
      e.minV = Math.min(e.minV, vs[i]); e.maxV = Math.max(e.maxV, vs[i]);
    }
    return us.length ? e : {minU: -5, maxU: 5, minV: -5, maxV: 5};
  }

  function addPose(p) {
    const f = Number(p.frameIndex);
    if (f <= data.last || (p.error && p.error.code) || !p.worldFromCam) return;
    const t = p.worldFromCam.translation, q = p.worldFromCam.rotation;
    const stats = p.stats || {}, timings = p.timings || {};
    const n = data.x.length;
    const step = n ? Math.hypot(t.x - data.x[n - 1], t.z - data.z[n - 1]) : 0;
    data.frame.push(f);
    data.x.push(t.x);
    data.z.push(t.z);
    data.dist.push(n ? data.dist[n - 1] + step : 0);
    data.height.push(-t.y);  // camera y points down
    data.inliers.push(stats.numInliers || 0);
    data.temporal.push(stats.numTemporalMatches || 0);
    data.rmse.push(stats.reprojectionRmsePx || 0);
    data.trackMs.push(timings.totalMs || 0);
    data.state = String(p.state).replace('TRACKING_STATE_', '');
    if (data.state === 'LOST') { data.lostFrames.push(f); data.lostAt.push(n); }
    // The camera's optical axis (R * [0 0 1]) projected on x-z.
    data.forward = [2 * (q.x * q.z + q.w * q.y), 1 - 2 * (q.x * q.x + q.y * q.y)];
    data.last = f;
    dirty = true;
  }

  function drawMarker(ctx, view, u, v, dir) {
    const [x, y] = view.toPixel(u, v);
    const a = Math.atan2(-dir[1], dir[0]);
    ctx.save();
    ctx.translate(x, y);
    ctx.rotate(a);
    ctx.fillStyle = 'rgb(249, 115, 22)';
    ctx.beginPath();
    ctx.moveTo(14, 0); ctx.lineTo(-7, 7); ctx.lineTo(-7, -7); ctx.closePath();
    ctx.fill();
    ctx.restore();
  }

  function drawTop() {
    const {ctx, w, h} = Plot.prepare(topCanvas);
    top.w = w; top.h = h;
    const n = data.x.length;
    if (!manual) top.fit(extentOf(data.x, data.z), 30);
    if (follow.checked && n) { top.cu = data.x[n - 1]; top.cv = data.z[n - 1]; }
    Plot.drawGrid(ctx, top);
    ctx.fillStyle = Plot.LOST_COLOR;
    for (const i of data.lostAt) {
      const [x, y] = top.toPixel(data.x[i], data.z[i]);
      ctx.fillRect(x - 3, y - 3, 6, 6);
    }
    // Under the path, so the path's own pixels show its whole extent.
    if (n) drawMarker(ctx, top, data.x[n - 1], data.z[n - 1], data.forward);
    Plot.drawPath(ctx, top, data.x, data.z);
  }

  function drawSide() {
    const {ctx, w, h} = Plot.prepare(sideCanvas);
    side.w = w; side.h = h;
    side.fit(extentOf(data.dist, data.height), 30);
    Plot.drawGrid(ctx, side);
    Plot.drawPath(ctx, side, data.dist, data.height);
  }

  function draw() {
    requestAnimationFrame(draw);
    if (dirty) render();
  }

  function render() {
    dirty = false;
    drawTop();
    drawSide();
    const maxFrame = data.last > 0 ? data.last : 1;
    let markers = 0;
    for (const [name, values] of [['inliers', data.inliers], ['temporal', data.temporal],
                                  ['rmse', data.rmse], ['track', data.trackMs]]) {
      markers = Plot.drawChart(document.getElementById(`chart-${name}`), data.frame, values,
                               data.lostFrames, maxFrame);
    }
    window.voView.frames = data.frame.length;
    window.voView.lostMarkers = markers;
    document.getElementById('frames').textContent = data.frame.length;
    document.getElementById('lost').textContent = data.lostFrames.length;
    const state = document.getElementById('state');
    state.textContent = data.state;
    state.className = `state-${data.state}`;
  }

  function setUpInput() {
    let drag = null;
    topCanvas.addEventListener('mousedown', (e) => { drag = [e.offsetX, e.offsetY]; });
    window.addEventListener('mouseup', () => { drag = null; });
    topCanvas.addEventListener('mousemove', (e) => {
      if (!drag) return;
      top.cu -= (e.offsetX - drag[0]) / top.scale;
      top.cv += (e.offsetY - drag[1]) / top.scale;
      drag = [e.offsetX, e.offsetY];
      manual = true; follow.checked = false; dirty = true;
    });
    topCanvas.addEventListener('wheel', (e) => {
      e.preventDefault();
      top.zoomAt(e.offsetX, e.offsetY, e.deltaY < 0 ? 1.2 : 1 / 1.2);
      manual = true; dirty = true;
    }, {passive: false});
    follow.addEventListener('change', () => { manual = manual || follow.checked; dirty = true; });
    document.getElementById('fit').onclick = () => {
      manual = false; follow.checked = false; dirty = true;
    };
    window.addEventListener('resize', () => { dirty = true; });
  }

  async function loadSummary() {
    const r = await fetch('/api/sessions');
    if (!r.ok) return;
    const s = ((await r.json()).sessions || []).find((x) => x.sessionId === id);
    if (s && s.label) document.getElementById('label').textContent = s.label;
  }

  async function start() {
    document.getElementById('short-id').textContent = id.slice(0, 12);
    setUpInput();
    requestAnimationFrame(draw);
    loadSummary();
    const r = await fetch(`${base}/trajectory`);
    const json = await r.json();
    if (!r.ok) {
      document.getElementById('live').textContent = json.message || `error ${r.status}`;
      document.getElementById('live').className = 'error';
      return;
    }
    (json.poses || []).forEach(addPose);
    window.voView.ready = true;
    const events = new EventSource(`${base}/events?from_frame=${data.last + 1}`);
    const live = document.getElementById('live');
    events.onmessage = (e) => { addPose(JSON.parse(e.data)); live.textContent = 'live'; };
    events.onerror = () => { live.textContent = 'reconnecting'; };
  }
  start();
})();
