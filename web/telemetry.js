// Reads the plotted signals out of a `GET /api/telemetry` answer, so the plots
// show the last seconds at once instead of filling up from the first frame.
// docs/api.md fixes `{"time": [...], "<field>": [...]}` but not how vector and nested
// fields are named, so several spellings are accepted; anything else gives null.

const AXES = ['x', 'y', 'z'];

function isNumArray(a, n) {
  return Array.isArray(a) && a.length === n && a.every((v) => v === null || typeof v === 'number');
}

function walk(body, pathStr) {
  let v = body;
  for (const k of pathStr.split('.')) {
    if (v == null || typeof v !== 'object') return undefined;
    v = v[k];
  }
  return v;
}

/** A scalar column: the first of `names` (dotted paths or flat keys) that is a numeric array of length n. */
function scalar(body, names, n) {
  for (const name of names) {
    const flat = body[name];
    if (isNumArray(flat, n)) return flat;
    const nested = walk(body, name);
    if (isNumArray(nested, n)) return nested;
  }
  return null;
}

/** Three columns of a vector field, or null. */
function vector(body, base, n) {
  const v = body[base];
  // rows: [[a, b, c], ...]
  if (Array.isArray(v) && v.length === n && v.every((r) => Array.isArray(r) && r.length === 3)) {
    return [0, 1, 2].map((i) => v.map((r) => (typeof r[i] === 'number' ? r[i] : null)));
  }
  // columns: [[a...], [b...], [c...]] or {x: [...], y: [...], z: [...]}
  if (Array.isArray(v) && v.length === 3 && v.every((c) => isNumArray(c, n))) return v;
  if (v && typeof v === 'object' && !Array.isArray(v) && AXES.every((a) => isNumArray(v[a], n))) return AXES.map((a) => v[a]);
  // flat keys
  for (const sfx of [(i) => `.${i}`, (i) => `_${i}`, (i) => `[${i}]`, (i) => `_${AXES[i]}`, (i) => `.${AXES[i]}`]) {
    const cols = [0, 1, 2].map((i) => body[base + sfx(i)]);
    if (cols.every((c) => isNumArray(c, n))) return cols;
  }
  return null;
}

/**
 * The plotted signals of a telemetry answer: {time, theta, phi, forces: [3][], error: [3][]}
 * (SI units, each column as long as `time`, null where a column is missing), or null
 * when the answer has no usable `time` column. Rows (an array of state objects,
 * bare or under `samples`) are accepted too. At most `maxPoints` samples are kept.
 */
export function telemetrySeries(body, maxPoints = 2000) {
  if (!body || typeof body !== 'object') return null;
  const rows = Array.isArray(body) ? body : Array.isArray(body.samples) ? body.samples : null;
  let out;
  if (rows) {
    const ok = rows.filter((r) => r && typeof r.time === 'number');
    if (!ok.length) return null;
    const col3 = (f) => [0, 1, 2].map((i) => ok.map((r) => (Array.isArray(r[f]) && typeof r[f][i] === 'number' ? r[f][i] : null)));
    out = {
      time: ok.map((r) => r.time),
      theta: ok.map((r) => (r.pendulum && typeof r.pendulum.theta === 'number' ? r.pendulum.theta : null)),
      phi: ok.map((r) => (r.pendulum && typeof r.pendulum.phi === 'number' ? r.pendulum.phi : null)),
      forces: col3('cable_forces'),
      error: col3('tracking_error'),
    };
  } else {
    const time = body.time;
    if (!Array.isArray(time) || !time.length || !time.every((t) => typeof t === 'number')) return null;
    const n = time.length;
    out = {
      time,
      theta: scalar(body, ['pendulum.theta', 'pendulum_theta', 'theta'], n),
      phi: scalar(body, ['pendulum.phi', 'pendulum_phi', 'phi'], n),
      forces: vector(body, 'cable_forces', n),
      error: vector(body, 'tracking_error', n),
    };
  }
  const n = out.time.length;
  if (n > maxPoints) {
    const k = Math.ceil(n / maxPoints);
    const pick = (a) => (a ? a.filter((_, i) => i % k === 0 || i === n - 1) : a);
    out = {
      time: pick(out.time),
      theta: pick(out.theta),
      phi: pick(out.phi),
      forces: out.forces && out.forces.map(pick),
      error: out.error && out.error.map(pick),
    };
  }
  return out;
}
