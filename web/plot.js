// A small scrolling time plot on a canvas: the last `window` seconds of a few
// series, autoscaled, with optional horizontal limit lines. With `elapsed` it
// shows a fixed record instead (a preview's prediction): all of it, the time
// axis in seconds from its first sample.

/** Ticks at 1, 2 or 5 times a power of ten covering [lo, hi]. */
export function niceTicks(lo, hi, target = 4) {
  if (!(hi > lo)) return { step: 1, ticks: [lo] };
  const raw = (hi - lo) / target;
  const p = Math.pow(10, Math.floor(Math.log10(raw)));
  const m = raw / p;
  const step = (m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10) * p;
  const ticks = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) ticks.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return { step, ticks };
}

function decimalsFor(step) {
  return Math.max(0, Math.min(6, -Math.floor(Math.log10(step) + 1e-9)));
}

export class ScrollPlot {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {{series: {label: string, color: string, dash?: number[]}[], window?: number,
   *          minSpan?: number, zeroBased?: boolean, elapsed?: boolean}} opts
   *  minSpan: the smallest y range shown (in plotted units), so noise is not blown up.
   *  elapsed: show every sample, time counted from the first (set them with `show`).
   */
  constructor(canvas, opts) {
    this.canvas = canvas;
    this.series = opts.series;
    this.window = opts.window ?? 20;
    this.minSpan = opts.minSpan ?? 1e-9;
    this.zeroBased = opts.zeroBased ?? false;
    this.elapsed = opts.elapsed ?? false;
    this.limits = [];
    this.t = [];
    this.y = this.series.map(() => []);
    this.dirty = true;
    const ro = new ResizeObserver(() => {
      this.dirty = true;
    });
    ro.observe(canvas);
  }

  /** Horizontal reference lines [{value, label}] drawn when inside the y range. */
  setLimits(limits) {
    this.limits = limits;
    this.dirty = true;
  }

  clear() {
    this.t = [];
    this.y = this.series.map(() => []);
    this.dirty = true;
  }

  /**
   * Puts history in front of the live samples: `times` ascending, `columns[k]`
   * the values of series k (plotted units). Live samples after the history stay.
   */
  prefill(times, columns) {
    if (!times.length) return;
    const end = times[times.length - 1];
    const keep = this.t.findIndex((t) => t > end);
    const liveT = keep < 0 ? [] : this.t.slice(keep);
    const liveY = this.y.map((s) => (keep < 0 ? [] : s.slice(keep)));
    const clean = (v) => (typeof v === 'number' && Number.isFinite(v) ? v : null);
    this.t = [...times, ...liveT];
    this.y = this.y.map((_, k) => [...times.map((_, i) => clean(columns[k] ? columns[k][i] : null)), ...liveY[k]]);
    this.dirty = true;
  }

  /** Replaces the samples with `times` and `columns` (as `prefill` takes them). */
  show(times, columns) {
    this.clear();
    this.prefill(times, columns);
  }

  /** Appends a sample; values in plotted units (null for a gap). */
  push(t, values) {
    const n = this.t.length;
    if (n && t < this.t[n - 1] - 0.5) this.clear(); // time went back: the server restarted
    else if (n && t <= this.t[n - 1]) return; // already have it
    this.t.push(t);
    values.forEach((v, i) => this.y[i].push(typeof v === 'number' && Number.isFinite(v) ? v : null));
    const cut = t - this.window * 1.05;
    let k = 0;
    while (k < this.t.length && this.t[k] < cut) k++;
    if (k > 0) {
      this.t.splice(0, k);
      this.y.forEach((s) => s.splice(0, k));
    }
    this.dirty = true;
  }

  /** Time grid lines, `at` seconds after the plot's start: every 5 s to "now", or from 0 s for a record. */
  timeTicks(span, pw) {
    const out = [];
    if (!this.elapsed) {
      for (let s = 0; s <= this.window; s += 5) {
        const now = s === this.window;
        out.push({ at: s, label: now ? 'now' : `${s - this.window} s`, align: now ? 'right' : 'center' });
      }
      return out;
    }
    const { step, ticks } = niceTicks(0, span, Math.max(2, Math.floor(pw / 60)));
    const dec = decimalsFor(step);
    for (const v of ticks) out.push({ at: v, label: `${v.toFixed(dec)} s`, align: v === 0 ? 'left' : v > span - step * 0.3 ? 'right' : 'center' });
    return out;
  }

  draw() {
    if (!this.dirty) return;
    this.dirty = false;
    const c = this.canvas;
    const dpr = window.devicePixelRatio || 1;
    const w = c.clientWidth;
    const h = c.clientHeight;
    if (!w || !h) return;
    if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) {
      c.width = Math.round(w * dpr);
      c.height = Math.round(h * dpr);
    }
    const g = c.getContext('2d');
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, w, h);
    const left = 52;
    const right = 8;
    const top = 6;
    const bottom = 20;
    const pw = w - left - right;
    const ph = h - top - bottom;

    const tEnd = this.t.length ? this.t[this.t.length - 1] : 0;
    const tStart = this.elapsed ? (this.t.length ? this.t[0] : 0) : tEnd - this.window;
    const span = this.elapsed ? Math.max(tEnd - tStart, 1e-6) : this.window;
    let lo = Infinity;
    let hi = -Infinity;
    for (const s of this.y) {
      for (let i = 0; i < s.length; i++) {
        if (this.t[i] < tStart) continue;
        const v = s[i];
        if (v === null) continue;
        if (v < lo) lo = v;
        if (v > hi) hi = v;
      }
    }
    if (!(hi >= lo)) {
      lo = 0;
      hi = 1;
    }
    if (this.zeroBased) lo = Math.min(lo, 0);
    if (hi - lo < this.minSpan) {
      const mid = this.zeroBased && lo === 0 ? this.minSpan / 2 : (hi + lo) / 2;
      lo = mid - this.minSpan / 2;
      hi = mid + this.minSpan / 2;
      if (this.zeroBased && lo < 0) {
        hi -= lo;
        lo = 0;
      }
    }
    const pad = (hi - lo) * 0.08;
    if (!(this.zeroBased && lo === 0)) lo -= pad;
    hi += pad;
    const X = (t) => left + ((t - tStart) / span) * pw;
    const Y = (v) => top + (1 - (v - lo) / (hi - lo)) * ph;

    // grid and labels
    g.font = '11px system-ui, sans-serif';
    g.fillStyle = '#4a5260';
    g.strokeStyle = '#e1e4ea';
    g.lineWidth = 1;
    const { step, ticks } = niceTicks(lo, hi, Math.max(2, Math.floor(ph / 28)));
    const dec = decimalsFor(step);
    g.textAlign = 'right';
    g.textBaseline = 'middle';
    for (const v of ticks) {
      const y = Math.round(Y(v)) + 0.5;
      g.beginPath();
      g.moveTo(left, y);
      g.lineTo(left + pw, y);
      g.stroke();
      g.fillText(v.toFixed(dec).replace(/^-(0\.?0*)$/, '$1'), left - 4, y);
    }
    g.textBaseline = 'top';
    for (const { at, label, align } of this.timeTicks(span, pw)) {
      const x = Math.round(X(tStart + at)) + 0.5;
      g.beginPath();
      g.moveTo(x, top);
      g.lineTo(x, top + ph);
      g.stroke();
      g.textAlign = align;
      g.fillText(label, x, top + ph + 4);
    }
    g.strokeStyle = '#9aa1ad';
    g.strokeRect(left + 0.5, top + 0.5, pw, ph);

    // limit lines
    g.save();
    g.setLineDash([5, 4]);
    g.strokeStyle = '#b91c1c';
    g.fillStyle = '#b91c1c';
    g.textAlign = 'left';
    g.textBaseline = 'bottom';
    for (const l of this.limits) {
      if (l.value < lo || l.value > hi) continue;
      const y = Math.round(Y(l.value)) + 0.5;
      g.beginPath();
      g.moveTo(left, y);
      g.lineTo(left + pw, y);
      g.stroke();
      if (l.label) g.fillText(l.label, left + 4, y - 1);
    }
    g.restore();

    // series
    g.save();
    g.beginPath();
    g.rect(left, top, pw, ph);
    g.clip();
    g.lineWidth = 1.75;
    g.lineJoin = 'round';
    this.series.forEach((s, k) => {
      g.strokeStyle = s.color;
      g.setLineDash(s.dash || []);
      g.beginPath();
      let pen = false;
      const ys = this.y[k];
      for (let i = 0; i < this.t.length; i++) {
        const v = ys[i];
        if (v === null) {
          pen = false;
          continue;
        }
        const x = X(this.t[i]);
        const y = Y(v);
        if (pen) g.lineTo(x, y);
        else g.moveTo(x, y);
        pen = true;
      }
      g.stroke();
    });
    g.restore();
  }
}
