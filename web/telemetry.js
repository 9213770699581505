// Reads the plotted signals out of a `GET /api/telemetry` answer, so the plots
// show the last seconds at once instead of filling up from the first frame.
// The answer's one shape (docs/api.md, "Telemetry"; the server's
// `telemetry::Columns`): `{"time": [...], "pendulum": {"theta": [...], "phi": [...]},
// "cable_forces": [[f1, f2, f3], ...], "tracking_error": [[x, y, z], ...], ...}`,
// every column as long as `time`.

function isNumArray(a, n) {
  return Array.isArray(a) && a.length === n && a.every((v) => v === null || typeof v === 'number');
}

/** A column of rows `[a, b, c]` as three columns, or null if it is not one of length n. */
function vector(rows, n) {
  if (!Array.isArray(rows) || rows.length !== n || !rows.every((r) => Array.isArray(r) && r.length === 3)) return null;
  return [0, 1, 2].map((i) => rows.map((r) => (typeof r[i] === 'number' ? r[i] : null)));
}

/**
 * The plotted signals of a telemetry answer: {time, theta, phi, forces: [3][], error: [3][]}
 * (SI units, each column as long as `time`, null where a column is missing or
 * malformed), or null when the answer has no usable `time` column. At most
 * `maxPoints` samples are kept (the last always).
 */
export function telemetrySeries(body, maxPoints = 2000) {
  if (!body || typeof body !== 'object') return null;
  const time = body.time;
  if (!Array.isArray(time) || !time.length || !time.every((t) => typeof t === 'number')) return null;
  const n = time.length;
  const p = body.pendulum && typeof body.pendulum === 'object' ? body.pendulum : {};
  let out = {
    time,
    theta: isNumArray(p.theta, n) ? p.theta : null,
    phi: isNumArray(p.phi, n) ? p.phi : null,
    forces: vector(body.cable_forces, n),
    error: vector(body.tracking_error, n),
  };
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
