'use strict';
// The sessions table: polls /api/sessions (ListSessionsResponse JSON) and
// derives fps from the change in frames over the server's own activity
// clock, so a slow or throttled page still shows the server's rate.
(function () {
  const POLL_MS = 1000;
  const previous = new Map();  // session id -> {frames, t}
  const body = document.getElementById('sessions');

  function shortId(id) { return id.length > 12 ? id.slice(0, 12) : id; }
  function stateName(s) { return String(s || '').replace('TRACKING_STATE_', '') || '-'; }

  async function latencyMs(s) {
    if (s.lastFrameIndex === undefined) return null;
    const r = await fetch(`/api/sessions/${encodeURIComponent(s.sessionId)}/trajectory` +
                          `?from_frame=${s.lastFrameIndex}`);
    if (!r.ok) return null;
    const poses = (await r.json()).poses || [];
    return poses.length ? poses[poses.length - 1].serverTimings.totalMs : null;
  }

  function cell(row, text, cls) {
    const td = row.insertCell();
    td.textContent = text;
    if (cls) td.className = cls;
  }

  // RFC 3339 with nanoseconds, cut to what Date.parse reads everywhere.
  function millis(time) { return Date.parse(String(time).replace(/(\.\d{3})\d*Z$/, '$1Z')); }

  async function render(sessions) {
    const latencies = await Promise.all(sessions.map(latencyMs));
    body.replaceChildren();
    sessions.forEach((s, i) => {
      const frames = Number(s.framesProcessed);
      const t = millis(s.lastActivityTime);
      const before = previous.get(s.sessionId);
      const fps = before && t > before.t ? (frames - before.frames) * 1000 / (t - before.t) : 0;
      previous.set(s.sessionId, {frames, t});
      const row = body.insertRow();
      row.dataset.id = s.sessionId;
      row.onclick = () => { location.href = `/sessions/${encodeURIComponent(s.sessionId)}`; };
      cell(row, s.label || '(no label)');
      cell(row, shortId(s.sessionId), 'muted');
      cell(row, frames, 'num');
      const state = stateName(s.state);
      cell(row, state, `state-${state}`);
      cell(row, fps.toFixed(1), 'num');
      cell(row, latencies[i] === null ? '-' : `${latencies[i].toFixed(1)} ms`, 'num');
      cell(row, s.numWatchers, 'num');
    });
    document.getElementById('empty').hidden = sessions.length > 0;
  }

  async function poll() {
    const status = document.getElementById('status');
    try {
      const r = await fetch('/api/sessions');
      const json = await r.json();
      if (!r.ok) throw new Error(json.message || r.status);
      await render(json.sessions || []);
      status.textContent = `updated ${new Date().toLocaleTimeString()}`;
      status.className = 'muted controls';
    } catch (e) {
      status.textContent = `cannot load sessions: ${e.message}`;
      status.className = 'error controls';
    }
    setTimeout(poll, POLL_MS);
  }
  poll();
})();
