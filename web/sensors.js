// Sensor health (the state's `sensors`) and sensor faults (`/api/sim/faults`)
// as the page shows them. DOM-free, so the unit tests can run it in Node.

import { num, fixed } from './format.js';

export const TRACKERS = 4;
export const ENCODERS = 3;

/** Badge text of one sensor state: a symbol and a word, never colour alone. */
const STATE_TEXT = { ok: '✓', no_beam: '✕ no beam', missing: '✕ missing', rejected: '! rejected', rejoining: '↻ rejoining' };

/** 'T2' for tracker 1, 'E1' for encoder 0. */
export function sensorName(sensor, index) {
  return `${sensor === 'encoder' ? 'E' : 'T'}${Number(index) + 1}`;
}

/** "T2 ✕ no beam", "E1 ✓"; an unknown state shows as given, a missing one as "—". */
export function sensorBadgeText(name, state) {
  if (typeof state !== 'string' || !state) return `${name} —`;
  return `${name} ${STATE_TEXT[state] || state.replace(/_/g, ' ')}`;
}

/** The state in words, for a tooltip: "no beam". */
export function stateWords(state) {
  return typeof state === 'string' && state ? state.replace(/_/g, ' ') : 'not reported';
}

/**
 * The state's `sensors` read defensively: {trackers: [4], encoders: [3]}
 * (entries '' when not reported), `degraded`, the sensors in use (state
 * 'ok'), the names of the others, and whether the reflector comes from the
 * pendulum model (fewer than three trackers in use). null: not reported.
 */
export function sensorHealth(sensors) {
  if (!sensors || typeof sensors !== 'object') return null;
  const list = (a, n) => Array.from({ length: n }, (_, i) => (Array.isArray(a) && typeof a[i] === 'string' ? a[i] : ''));
  const trackers = list(sensors.trackers, TRACKERS);
  const encoders = list(sensors.encoders, ENCODERS);
  const ok = (a) => a.filter((s) => s === 'ok').length;
  const bad = [
    ...trackers.map((s, i) => (s && s !== 'ok' ? sensorName('tracker', i) : null)),
    ...encoders.map((s, i) => (s && s !== 'ok' ? sensorName('encoder', i) : null)),
  ].filter(Boolean);
  const reported = trackers.some(Boolean);
  return {
    trackers,
    encoders,
    degraded: sensors.degraded === true,
    trackersOk: ok(trackers),
    encodersOk: ok(encoders),
    bad,
    pendulumModel: reported && ok(trackers) < 3,
  };
}

/** The state card's note while degraded: what is in use and what that means. */
export function degradedNote(h) {
  if (!h || !h.degraded) return '';
  const parts = [`Degraded: ${h.trackersOk} of ${TRACKERS} trackers and ${h.encodersOk} of ${ENCODERS} encoders in use.`];
  if (h.pendulumModel) parts.push('With fewer than three trackers the reflector position comes from the pendulum model.');
  return parts.join(' ');
}

/** The top bar badge: "⚠ degraded: T2, E3". */
export function degradedBadgeText(h) {
  return h && h.bad.length ? `⚠ degraded: ${h.bad.join(', ')}` : '⚠ degraded';
}

export const KIND_TEXT = { beam_loss: 'beam loss', outlier: 'outlier', stuck: 'stuck' };
/** Kinds that take a magnitude. */
export const WITH_MAGNITUDE = new Set(['outlier', 'stuck']);

/**
 * The body of `POST /api/sim/faults` from the form's strings: index as a
 * number, duration in s, magnitude given in mm and sent in metres (only for
 * outlier and stuck; empty: left out, the server takes 0). Throws naming an
 * empty or non-numeric field; the ranges are the server's to check.
 */
export function faultBody({ sensor, index, kind, duration, magnitudeMm }) {
  const number = (v, name) => {
    const t = String(v ?? '').trim();
    if (t === '') throw new Error(`${name} is empty`);
    const x = Number(t);
    if (!Number.isFinite(x)) throw new Error(`${name} is not a number`);
    return x;
  };
  const body = { sensor, index: number(index, 'index'), kind, duration: number(duration, 'duration') };
  if (WITH_MAGNITUDE.has(kind) && String(magnitudeMm ?? '').trim() !== '') body.magnitude = number(magnitudeMm, 'magnitude') / 1000;
  return body;
}

/** One fault as the table shows it: "beam loss, 5 s", "outlier +10 mm, one sample". */
export function faultText(f) {
  const kind = KIND_TEXT[f.kind] || String(f.kind);
  const m = num(f.magnitude);
  const mag = WITH_MAGNITUDE.has(f.kind) && m !== null ? ` ${m >= 0 ? '+' : '−'}${fixed(Math.abs(m) * 1000, 1)} mm` : '';
  const d = num(f.duration);
  const dur = d === null ? '' : d === 0 ? ', one sample' : `, ${Number(d.toFixed(3))} s`;
  return `${kind}${mag}${dur}`;
}

/** When it acts, in simulated s: "55.7–60.7". */
export function faultSpan(f) {
  return `${fixed(f.start, 1)}–${fixed(f.end, 1)}`;
}
