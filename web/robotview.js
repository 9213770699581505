// The robot drawn in one plane (top view x-y, side views x-z or y-z) on a canvas.

/** Colour of a cable force against the limits: blue (low) through violet to red (high). */
export function forceColor(f, fmin, fmax) {
  if (typeof f !== 'number' || !Number.isFinite(f)) return '#6b7280';
  const t = Math.max(0, Math.min(1, (f - fmin) / (fmax - fmin || 1)));
  // hue 220 (blue) -> 300 (violet) -> 360 (red); lightness kept dark for contrast on white
  const hue = (220 + 140 * t) % 360;
  return `hsl(${hue.toFixed(0)} 75% ${(42 - 6 * t).toFixed(0)}%)`;
}

/** Payload marker colours: amber squares; the held one filled brighter and larger. Text 7:1 on white. */
const PAYLOAD = { fill: '#fef3c7', heldFill: '#fbbf24', stroke: '#92400e', text: '#78350f' };

/** The preview's predicted path (violet, 6:1 on white). */
export const GHOST = '#7c3aed';

/**
 * Laser trackers: sky blue with their beam to the reflector (5.9:1 on white);
 * without beam hollow grey with a cross and no beam; a rejected reading in
 * amber (5:1), its beam dashed. Labels 7:1 or better.
 */
export const TRACKER = { ok: '#0369a1', beam: 'rgba(3, 105, 161, 0.5)', off: '#4b5563', warn: '#b45309', warnText: '#92400e', label: '#075985' };

/** The state of tracker `i` in a state frame ('' when not reported). */
function trackerState(st, i) {
  const t = st && st.sensors && Array.isArray(st.sensors.trackers) ? st.sensors.trackers[i] : null;
  return typeof t === 'string' ? t : '';
}

const AXES = { xy: [0, 1], xz: [0, 2], yz: [1, 2] };
const NAMES = ['x', 'y', 'z'];

export class RobotView {
  /** @param {HTMLCanvasElement} canvas  @param {'xy'|'xz'|'yz'} plane */
  constructor(canvas, plane) {
    this.canvas = canvas;
    this.setPlane(plane);
    this.config = null;
    this.state = null;
    this.path = [];
    this.setGhost([]);
    this.payloads = [];
    this.dirty = true;
    new ResizeObserver(() => {
      this.dirty = true;
    }).observe(canvas);
  }

  setPlane(plane) {
    this.plane = plane;
    this.axes = AXES[plane];
    this.dirty = true;
  }

  setConfig(config) {
    this.config = config;
    this.dirty = true;
  }

  setState(state) {
    this.state = state;
    this.dirty = true;
  }

  /** Planned targets, in order: [{point: [x,y,z], label: string, active: bool}]. */
  setPath(path) {
    this.path = path;
    this.dirty = true;
  }

  /**
   * A preview's predicted reflector path, [[x,y,z], ...] (empty: none). Drawn
   * dashed in violet apart from the planned path; the canvas carries
   * `data-ghost` (its number of points) and `data-ghost-end` (its end, mm).
   */
  setGhost(points) {
    this.ghost = Array.isArray(points) ? points.filter((q) => Array.isArray(q) && q.length >= 3 && q.every(Number.isFinite)) : [];
    const ds = this.canvas.dataset;
    const end = this.ghost[this.ghost.length - 1];
    ds.ghost = String(this.ghost.length);
    ds.ghostEnd = end ? end.map((x) => (x * 1000).toFixed(3)).join(',') : '';
    this.dirty = true;
  }

  /** The cell's payloads, as `GET /api/payloads` lists them: [{name, position: [x,y,z], held}]. */
  setPayloads(payloads) {
    this.payloads = Array.isArray(payloads) ? payloads : [];
    this.dirty = true;
  }

  /**
   * Where each payload is drawn: the held one at the reflector of the latest
   * state (the state's `payload` is fresher than the polled list), the others
   * where they rest. [{name, point, held}]
   */
  payloadMarks() {
    const st = this.state;
    const refl = st && Array.isArray(st.reflector) ? st.reflector : null;
    const live = st && 'payload' in st; // the state says what is held; trust it over the poll
    const out = [];
    for (const p of this.payloads) {
      if (!p || typeof p.name !== 'string') continue;
      const held = live ? st.payload === p.name : p.held === true;
      const point = held && refl ? refl : p.position;
      if (!Array.isArray(point) || point.length < 3 || !point.every(Number.isFinite)) continue;
      out.push({ name: p.name, point, held });
    }
    return out;
  }

  /** Tracker positions from the config, [[x,y,z], ...] (valid ones only). */
  trackers() {
    const t = this.config && Array.isArray(this.config.trackers) ? this.config.trackers : [];
    return t.filter((q) => Array.isArray(q) && q.length >= 3 && q.every(Number.isFinite));
  }

  /**
   * Where each tracker is drawn, in canvas pixels, with its state:
   * [{name, x, y, state, group}]. Trackers that fall on one spot in this
   * plane are set side by side, 12 px apart, so each keeps its own look and beam.
   */
  trackerMarks(P) {
    const marks = this.trackers().map((q, i) => {
      const [x, y] = P(q);
      return { name: `T${i + 1}`, x, y, state: trackerState(this.state, i), group: i };
    });
    for (const m of marks) {
      const first = marks.find((o) => Math.hypot(o.x - m.x, o.y - m.y) < 8);
      m.group = first.group;
    }
    const byGroup = new Map();
    for (const m of marks) byGroup.set(m.group, [...(byGroup.get(m.group) || []), m]);
    for (const group of byGroup.values()) {
      group.forEach((m, k) => {
        m.x += (k - (group.length - 1) / 2) * 12;
      });
    }
    return marks;
  }

  bounds() {
    const [a, b] = this.axes;
    const pts = [];
    const p = this.config && Array.isArray(this.config.pulleys) ? this.config.pulleys : [];
    for (const q of p) if (Array.isArray(q)) pts.push(q);
    for (const q of this.trackers()) pts.push(q);
    if (this.plane !== 'xy') pts.push([0, 0, 0]);
    if (!pts.length) pts.push([-1, -1, 0], [1, 1, 2]);
    let minA = Math.min(...pts.map((q) => q[a]));
    let maxA = Math.max(...pts.map((q) => q[a]));
    let minB = Math.min(...pts.map((q) => q[b]));
    let maxB = Math.max(...pts.map((q) => q[b]));
    const m = 0.12 * Math.max(maxA - minA, maxB - minB, 0.5);
    return { minA: minA - m, maxA: maxA + m, minB: minB - m, maxB: maxB + m };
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
    const [ia, ib] = this.axes;
    const bb = this.bounds();
    const padL = 34;
    const padB = 24;
    const padT = 8;
    const padR = 8;
    const s = Math.min((w - padL - padR) / (bb.maxA - bb.minA), (h - padT - padB) / (bb.maxB - bb.minB));
    const cx = padL + (w - padL - padR - s * (bb.maxA - bb.minA)) / 2;
    const cy = padT + (h - padT - padB - s * (bb.maxB - bb.minB)) / 2;
    const P = (v) => [cx + (v[ia] - bb.minA) * s, cy + (bb.maxB - v[ib]) * s];

    // grid every 0.5 m
    g.font = '11px system-ui, sans-serif';
    g.strokeStyle = '#e1e4ea';
    g.fillStyle = '#4a5260';
    g.lineWidth = 1;
    const x0 = cx;
    const x1 = cx + (bb.maxA - bb.minA) * s;
    const y0 = cy;
    const y1 = cy + (bb.maxB - bb.minB) * s;
    g.textAlign = 'center';
    g.textBaseline = 'top';
    for (let v = Math.ceil(bb.minA * 2) / 2; v <= bb.maxA; v += 0.5) {
      const x = Math.round(cx + (v - bb.minA) * s) + 0.5;
      g.beginPath();
      g.moveTo(x, y0);
      g.lineTo(x, y1);
      g.stroke();
      g.fillText(v.toFixed(1), x, y1 + 3);
    }
    g.textAlign = 'right';
    g.textBaseline = 'middle';
    for (let v = Math.ceil(bb.minB * 2) / 2; v <= bb.maxB; v += 0.5) {
      const y = Math.round(cy + (bb.maxB - v) * s) + 0.5;
      g.beginPath();
      g.moveTo(x0, y);
      g.lineTo(x1, y);
      g.stroke();
      g.fillText(v.toFixed(1), x0 - 3, y);
    }
    g.fillStyle = '#1f2937';
    g.font = '600 11px system-ui, sans-serif';
    g.textAlign = 'right';
    g.textBaseline = 'bottom';
    const axisA = `${NAMES[ia]} [m] →`;
    const axisB = `↑ ${NAMES[ib]} [m]`;
    const axisAw = g.measureText(axisA).width;
    const axisBw = g.measureText(axisB).width;
    g.fillText(axisA, x1, y1 - 2);
    g.textAlign = 'left';
    g.textBaseline = 'top';
    g.fillText(axisB, x0 + 3, y0 + 2);
    if (this.plane !== 'xy') {
      // floor
      const [, fy] = P([0, 0, 0]);
      g.strokeStyle = '#6b7280';
      g.lineWidth = 2;
      g.beginPath();
      g.moveTo(x0, fy);
      g.lineTo(x1, fy);
      g.stroke();
    }

    const cfg = this.config || {};
    const pulleys = Array.isArray(cfg.pulleys) ? cfg.pulleys : [];
    const st = this.state;
    const fmin = typeof cfg.force_min === 'number' ? cfg.force_min : 0;
    const fmax = typeof cfg.force_max === 'number' ? cfg.force_max : 50;
    const cp = st && Array.isArray(st.connection_point) ? st.connection_point : null;
    const refl = st && Array.isArray(st.reflector) ? st.reflector : null;
    // Labels are placed last, each beside its marker where it covers no marker and no other label.
    const labels = new LabelPlacer(g, w, h);
    labels.block(x1 - axisAw, y1 - 15, x1, y1 - 2); // the axis names: no label over them
    labels.block(x0 + 3, y0 + 2, x0 + 3 + axisBw, y0 + 15);

    // tracker beams to the reflector, under everything else (none for a tracker without beam)
    const trackers = this.trackerMarks(P);
    const beams = [];
    if (refl) {
      const [rx, ry] = P(refl);
      trackers.forEach(({ x, y, state }, i) => {
        if (state === 'no_beam') return;
        const warn = state === 'rejected';
        g.save();
        g.strokeStyle = warn ? TRACKER.warn : TRACKER.beam;
        g.lineWidth = warn ? 1.5 : 1;
        g.setLineDash(warn ? [5, 4] : []);
        g.beginPath();
        g.moveTo(x, y);
        g.lineTo(rx, ry);
        g.stroke();
        g.restore();
        beams.push(`T${i + 1}`);
      });
    }
    const ts = trackers.map((t) => t.state).join(',');
    if (this.canvas.dataset.trackers !== ts) this.canvas.dataset.trackers = ts; // for the browser test
    const bs = beams.join(' ');
    if (this.canvas.dataset.beams !== bs) this.canvas.dataset.beams = bs;

    // cables, coloured by commanded force
    if (cp) {
      pulleys.forEach((p, i) => {
        const f = st.cable_forces ? st.cable_forces[i] : null;
        const [ax, ay] = P(p);
        const [bx, by] = P(cp);
        g.strokeStyle = forceColor(f, fmin, fmax);
        g.lineWidth = 3;
        g.beginPath();
        g.moveTo(ax, ay);
        g.lineTo(bx, by);
        g.stroke();
        if (typeof f === 'number') {
          const mx = ax + (bx - ax) * 0.45;
          const my = ay + (by - ay) * 0.45;
          const label = `${f.toFixed(2)} N`;
          g.font = '600 11px system-ui, sans-serif';
          const tw = g.measureText(label).width;
          g.fillStyle = 'rgba(255,255,255,0.9)';
          g.fillRect(mx - tw / 2 - 3, my - 8, tw + 6, 16);
          labels.block(mx - tw / 2 - 3, my - 8, mx + tw / 2 + 3, my + 8);
          g.fillStyle = forceColor(f, fmin, fmax);
          g.textAlign = 'center';
          g.textBaseline = 'middle';
          g.fillText(label, mx, my);
        }
      });
    }

    // planned path: reference -> active target -> queued targets
    const showPath = this.path.length && st && Array.isArray(st.reference);
    if (showPath) {
      g.save();
      g.strokeStyle = '#0f766e';
      g.lineWidth = 1.5;
      g.setLineDash([6, 4]);
      g.beginPath();
      const [rx, ry] = P(st.reference);
      g.moveTo(rx, ry);
      for (const q of this.path) {
        const [qx, qy] = P(q.point);
        g.lineTo(qx, qy);
      }
      g.stroke();
      g.restore();
      for (const q of this.path) {
        const [qx, qy] = P(q.point);
        g.fillStyle = q.active ? '#0f766e' : '#ffffff';
        g.strokeStyle = '#0f766e';
        g.lineWidth = 2;
        g.beginPath();
        g.moveTo(qx, qy - 6);
        g.lineTo(qx + 6, qy);
        g.lineTo(qx, qy + 6);
        g.lineTo(qx - 6, qy);
        g.closePath();
        g.fill();
        g.stroke();
        labels.block(qx - 6, qy - 6, qx + 6, qy + 6);
      }
    }

    // pulleys
    pulleys.forEach((p) => {
      const [x, y] = P(p);
      g.fillStyle = '#1f2937';
      g.fillRect(x - 5, y - 5, 10, 10);
      labels.block(x - 5, y - 5, x + 5, y + 5);
    });

    // trackers: a triangle (the head); hollow and crossed out without beam, amber when rejected
    for (const { x, y, state } of trackers) {
      drawTracker(g, x, y, state);
      labels.block(x - 7, y - 7, x + 7, y + 6);
    }

    // payloads: resting ones where they rest, the held one at the reflector (drawn under it)
    const marks = this.payloadMarks();
    const ds = this.canvas.dataset;
    const names = marks.map((m) => m.name).join(' ');
    const held = marks.filter((m) => m.held).map((m) => m.name).join(' ');
    if (ds.payloads !== names) ds.payloads = names; // for the browser test: what this view shows
    if (ds.held !== held) ds.held = held;
    // payloads that fall on one spot in this plane (b and c in x-z, or one set down on another) share a label
    const groups = [];
    for (const m of marks) {
      const [x, y] = P(m.point);
      const near = groups.find((q) => Math.hypot(q.x - x, q.y - y) < 8);
      if (near) near.marks.push(m);
      else groups.push({ x, y, marks: [m] });
    }
    for (const q of groups) {
      const anyHeld = q.marks.some((m) => m.held);
      for (const m of [...q.marks].sort((a, b) => a.held - b.held)) {
        const [x, y] = P(m.point);
        const r = m.held ? 8 : 5;
        g.lineWidth = 2;
        g.fillStyle = m.held ? PAYLOAD.heldFill : PAYLOAD.fill;
        g.strokeStyle = PAYLOAD.stroke;
        g.fillRect(x - r, y - r, 2 * r, 2 * r);
        g.strokeRect(x - r, y - r, 2 * r, 2 * r);
        labels.block(x - r - 1, y - r - 1, x + r + 1, y + r + 1);
      }
      q.r = anyHeld ? 9 : 6;
      q.text = q.marks.map((m) => (m.held ? `${m.name} held` : m.name)).join(', ');
      q.bold = anyHeld;
    }

    if (!st && this.ghost.length) this.drawGhost(g, P, labels);
    if (st) {
      // rod
      if (cp && refl) {
        const [ax, ay] = P(cp);
        const [bx, by] = P(refl);
        g.strokeStyle = '#374151';
        g.lineWidth = 2.5;
        g.beginPath();
        g.moveTo(ax, ay);
        g.lineTo(bx, by);
        g.stroke();
      }
      // reference (target now): crosshair
      if (Array.isArray(st.reference)) {
        const [x, y] = P(st.reference);
        g.strokeStyle = '#0f766e';
        g.lineWidth = 2;
        g.beginPath();
        g.arc(x, y, 9, 0, 2 * Math.PI);
        g.moveTo(x - 13, y);
        g.lineTo(x + 13, y);
        g.moveTo(x, y - 13);
        g.lineTo(x, y + 13);
        g.stroke();
        labels.block(x - 10, y - 10, x + 10, y + 10);
      }
      // the preview's path over the reference (it starts there), under the connection point and reflector
      if (this.ghost.length) this.drawGhost(g, P, labels);
      if (cp) {
        const [x, y] = P(cp);
        g.fillStyle = '#1f2937';
        g.beginPath();
        g.arc(x, y, 5, 0, 2 * Math.PI);
        g.fill();
        labels.block(x - 5, y - 5, x + 5, y + 5);
      }
      if (refl) {
        const [x, y] = P(refl);
        g.fillStyle = '#c2410c';
        g.strokeStyle = '#ffffff';
        g.lineWidth = 1.5;
        g.beginPath();
        g.arc(x, y, 5.5, 0, 2 * Math.PI);
        g.fill();
        g.stroke();
        labels.block(x - 6, y - 6, x + 6, y + 6);
      }
    }

    // labels, most important first: pulleys, payloads, goal targets
    pulleys.forEach((p, i) => {
      const [x, y] = P(p);
      labels.place(`P${i + 1}`, x, y, 5, { color: '#1f2937' });
    });
    // trackers on one spot in this plane (T2 and T3 in x-z) share a label, coloured by the worst of them
    const tGroups = new Map();
    for (const t of trackers) tGroups.set(t.group, [...(tGroups.get(t.group) || []), t]);
    for (const group of tGroups.values()) {
      const text = group.map((t) => (t.state === 'no_beam' ? `${t.name} no beam` : t.state === 'rejected' ? `${t.name} rejected` : t.name)).join(', ');
      const has = (k) => group.some((t) => t.state === k);
      const color = has('no_beam') ? TRACKER.off : has('rejected') ? TRACKER.warnText : TRACKER.label;
      const x = group.reduce((a, t) => a + t.x, 0) / group.length;
      const r = 7 + 6 * (group.length - 1);
      labels.place(text, x, group[0].y, r, { color, bold: has('no_beam') || has('rejected') });
    }
    for (const q of groups) labels.place(q.text, q.x, q.y, q.r, { color: PAYLOAD.text, bold: q.bold });
    if (showPath) {
      for (const q of this.path) {
        const [qx, qy] = P(q.point);
        labels.place(q.label, qx, qy, 6, { color: '#0f5f58' });
      }
    }
    if (this.ghost.length) {
      const [ex, ey] = P(this.ghost[this.ghost.length - 1]);
      labels.place('preview', ex, ey, 6, { color: '#5b21b6' });
    }
  }

  /** A preview's predicted path: violet, short dashes on a white halo, a ring at its end. */
  drawGhost(g, P, labels) {
    const pts = this.ghost.map(P);
    g.save();
    g.lineJoin = 'round';
    g.lineCap = 'round';
    for (const [style, width, dash] of [
      ['rgba(255,255,255,0.85)', 4.5, []],
      [GHOST, 2.5, [4, 3]],
    ]) {
      g.strokeStyle = style;
      g.lineWidth = width;
      g.setLineDash(dash);
      g.beginPath();
      pts.forEach(([x, y], i) => (i ? g.lineTo(x, y) : g.moveTo(x, y)));
      g.stroke();
    }
    const [ex, ey] = pts[pts.length - 1];
    g.setLineDash([]);
    g.lineWidth = 2;
    g.strokeStyle = GHOST;
    g.beginPath();
    g.arc(ex, ey, 5, 0, 2 * Math.PI);
    g.stroke();
    g.restore();
    labels.block(ex - 6, ey - 6, ex + 6, ey + 6);
  }
}

/** One tracker at (x, y): 'ok' (or not reported) filled blue, 'no_beam' hollow grey crossed out, 'rejected' amber. */
function drawTracker(g, x, y, state) {
  const r = 7;
  g.save();
  g.beginPath();
  g.moveTo(x, y - r);
  g.lineTo(x + r * 0.9, y + r * 0.6);
  g.lineTo(x - r * 0.9, y + r * 0.6);
  g.closePath();
  g.lineWidth = 1.5;
  if (state === 'no_beam') {
    g.fillStyle = '#ffffff';
    g.strokeStyle = TRACKER.off;
    g.fill();
    g.stroke();
    g.lineWidth = 2;
    g.beginPath();
    g.moveTo(x - r, y - r);
    g.lineTo(x + r, y + r);
    g.moveTo(x + r, y - r);
    g.lineTo(x - r, y + r);
    g.stroke();
  } else {
    g.fillStyle = state === 'rejected' ? TRACKER.warn : TRACKER.ok;
    g.strokeStyle = '#ffffff';
    g.fill();
    g.stroke();
  }
  g.restore();
}

/**
 * Puts short labels beside their markers: tries the four corners and the two
 * sides of the marker and takes the first spot that overlaps no marker and no
 * label already placed (or the least overlapping one), on a white backing.
 */
class LabelPlacer {
  constructor(g, w, h) {
    this.g = g;
    this.w = w;
    this.h = h;
    this.taken = [];
  }

  block(x0, y0, x1, y1) {
    this.taken.push({ x0, y0, x1, y1 });
  }

  overlap(b) {
    let a = 0;
    for (const t of this.taken) {
      const dx = Math.min(b.x1, t.x1) - Math.max(b.x0, t.x0);
      const dy = Math.min(b.y1, t.y1) - Math.max(b.y0, t.y0);
      if (dx > 0 && dy > 0) a += dx * dy;
    }
    // leaving the canvas counts as overlap too
    const out = Math.max(0, -b.x0) + Math.max(0, b.x1 - this.w) + Math.max(0, -b.y0) + Math.max(0, b.y1 - this.h);
    return a + out * 20;
  }

  place(text, x, y, r, { color, bold = false }) {
    const g = this.g;
    g.font = `${bold ? 700 : 600} 11px system-ui, sans-serif`;
    const tw = g.measureText(text).width + 2;
    const th = 13;
    const gap = 2;
    const spots = [
      [x + r + gap, y - r - th + 3], // upper right
      [x + r + gap, y + r - 3], // lower right
      [x - r - gap - tw, y - r - th + 3], // upper left
      [x - r - gap - tw, y + r - 3], // lower left
      [x + r + gap, y - th / 2], // right
      [x - r - gap - tw, y - th / 2], // left
      [x - tw / 2, y - r - gap - th], // above
      [x - tw / 2, y + r + gap], // below
    ];
    let best = null;
    for (const [lx, ly] of spots) {
      const b = { x0: lx, y0: ly, x1: lx + tw, y1: ly + th };
      const o = this.overlap(b);
      if (!best || o < best.o) best = { b, o };
      if (o === 0) break;
    }
    const b = best.b;
    this.taken.push(b);
    g.fillStyle = 'rgba(255,255,255,0.85)';
    g.fillRect(b.x0, b.y0, tw, th);
    g.fillStyle = color;
    g.textAlign = 'left';
    g.textBaseline = 'middle';
    g.fillText(text, b.x0 + 1, b.y0 + th / 2 + 0.5);
  }
}
