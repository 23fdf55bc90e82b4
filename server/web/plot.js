'use strict';
// Canvas drawing shared by the session page: a metric 2-D view with pan and
// zoom, a metre grid, a decimated polyline, and per-frame charts.
const Plot = (function () {
  const PATH_COLOR = 'rgb(0, 120, 255)';
  const LOST_COLOR = 'rgb(220, 38, 38)';
  const GRID_COLOR = '#e5e7eb';
  const LABEL_COLOR = '#6b7280';
  // Points drawn per polyline at most: the data keeps every frame, the
  // picture needs no more than a few per pixel.
  const MAX_DRAWN_POINTS = 4000;

  // Sizes the backing store to the element's CSS size; returns the context
  // in CSS pixels.
  function prepare(canvas) {
    const dpr = window.devicePixelRatio || 1;
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr);
      canvas.height = Math.round(h * dpr);
    }
    const ctx = canvas.getContext('2d');
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    return {ctx, w, h};
  }

  // 1, 2 or 5 times a power of ten, so that `step * scale` >= minPx.
  function niceStep(scale, minPx) {
    const raw = minPx / scale;
    const p = Math.pow(10, Math.floor(Math.log10(raw)));
    for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
    return 10 * p;
  }

  // World (u, v) in metres -> canvas pixels: u to the right, v up.
  class View {
    constructor() { this.scale = 20; this.cu = 0; this.cv = 0; this.w = 1; this.h = 1; }
    toPixel(u, v) {
      return [this.w / 2 + (u - this.cu) * this.scale, this.h / 2 - (v - this.cv) * this.scale];
    }
    toWorld(px, py) {
      return [this.cu + (px - this.w / 2) / this.scale, this.cv - (py - this.h / 2) / this.scale];
    }
    fit(ext, margin) {
      const du = Math.max(ext.maxU - ext.minU, 1), dv = Math.max(ext.maxV - ext.minV, 1);
      this.scale = Math.min((this.w - 2 * margin) / du, (this.h - 2 * margin) / dv);
      this.cu = (ext.minU + ext.maxU) / 2;
      this.cv = (ext.minV + ext.maxV) / 2;
    }
    zoomAt(px, py, factor) {
      const [u, v] = this.toWorld(px, py);
      this.scale *= factor;
      const [u2, v2] = this.toWorld(px, py);
      this.cu += u - u2;
      this.cv += v - v2;
    }
  }

  function drawGrid(ctx, view) {
    const step = niceStep(view.scale, 60);
    const [u0, v1] = view.toWorld(0, 0), [u1, v0] = view.toWorld(view.w, view.h);
    ctx.lineWidth = 1;
    ctx.strokeStyle = GRID_COLOR;
    ctx.fillStyle = LABEL_COLOR;
    ctx.font = '11px system-ui, sans-serif';
    ctx.beginPath();
    for (let u = Math.ceil(u0 / step) * step; u <= u1; u += step) {
      const [x] = view.toPixel(u, 0);
      ctx.moveTo(Math.round(x) + 0.5, 0);
      ctx.lineTo(Math.round(x) + 0.5, view.h);
      ctx.fillText(`${+u.toFixed(6)} m`, x + 3, view.h - 4);
    }
    for (let v = Math.ceil(v0 / step) * step; v <= v1; v += step) {
      const [, y] = view.toPixel(0, v);
      ctx.moveTo(0, Math.round(y) + 0.5);
      ctx.lineTo(view.w, Math.round(y) + 0.5);
      ctx.fillText(`${+v.toFixed(6)} m`, 3, y - 3);
    }
    ctx.stroke();
  }

  // Every `stride`-th point and the last one.
  function decimated(n) {
    const stride = Math.max(1, Math.ceil(n / MAX_DRAWN_POINTS));
    const idx = [];
    for (let i = 0; i < n; i += stride) idx.push(i);
    if (n > 0 && idx[idx.length - 1] !== n - 1) idx.push(n - 1);
    return idx;
  }

  function drawPath(ctx, view, us, vs) {
    const idx = decimated(us.length);
    ctx.strokeStyle = PATH_COLOR;
    ctx.lineWidth = 2;
    ctx.lineJoin = 'round';
    ctx.beginPath();
    idx.forEach((i, k) => {
      const [x, y] = view.toPixel(us[i], vs[i]);
      if (k === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
    });
    ctx.stroke();
  }

  // Values over frame indices; lost frames are red ticks along the bottom.
  function drawChart(canvas, frames, values, lostFrames, maxFrame) {
    const {ctx, w, h} = prepare(canvas);
    const left = 40, bottom = 16, top = 6;
    let max = 0;
    for (const v of values) if (v > max) max = v;
    max = max > 0 ? max * 1.1 : 1;
    const xOf = (f) => left + (w - left - 4) * (maxFrame > 0 ? f / maxFrame : 0);
    const yOf = (v) => top + (h - top - bottom) * (1 - v / max);
    ctx.fillStyle = LABEL_COLOR;
    ctx.font = '11px system-ui, sans-serif';
    ctx.fillText(max < 10 ? max.toFixed(2) : Math.round(max), 2, top + 9);
    ctx.fillText('0', 2, h - bottom);
    ctx.fillText(`frame ${maxFrame}`, w - 80, h - 3);
    ctx.strokeStyle = GRID_COLOR;
    ctx.strokeRect(left + 0.5, top + 0.5, w - left - 4, h - top - bottom);
    // A faint band over the whole height, so a lost run is seen at a glance.
    ctx.fillStyle = 'rgba(220, 38, 38, 0.12)';
    const band = Math.max(2, (w - left - 4) / Math.max(maxFrame, 1));
    for (const f of lostFrames) ctx.fillRect(xOf(f) - band / 2, top, band, h - top - bottom);
    ctx.strokeStyle = LOST_COLOR;
    ctx.beginPath();
    for (const f of lostFrames) {
      ctx.moveTo(xOf(f), h - bottom);
      ctx.lineTo(xOf(f), h - bottom - 8);
    }
    ctx.stroke();
    ctx.strokeStyle = PATH_COLOR;
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    decimated(values.length).forEach((i, k) => {
      if (k === 0) ctx.moveTo(xOf(frames[i]), yOf(values[i]));
      else ctx.lineTo(xOf(frames[i]), yOf(values[i]));
    });
    ctx.stroke();
    return lostFrames.length;
  }

  return {View, prepare, drawGrid, drawPath, drawChart, PATH_COLOR, LOST_COLOR};
})();
