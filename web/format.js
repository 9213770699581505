// Number formatting for the operator page. Inputs are SI (m, rad, N, s);
// outputs are strings with the unit the label names.

/** A finite number, or null. */
export function num(v) {
  return typeof v === 'number' && Number.isFinite(v) ? v : null;
}

/** toFixed without a "-0.000" for values that round to zero. */
function fx(x, digits) {
  const s = x.toFixed(digits);
  return /^-0\.?0*$/.test(s) ? s.slice(1) : s;
}

/** Metres shown as millimetres with micrometre resolution: 0.05 -> "50.000". */
export function mm(v, digits = 3) {
  const x = num(v);
  return x === null ? '—' : fx(x * 1000, digits);
}

/** A small length (an error) with the unit picked for it: "12.3 µm" or "4.567 mm". */
export function smallLength(v) {
  const x = num(v);
  if (x === null) return '—';
  const a = Math.abs(x);
  if (a < 1e-3) return `${fx(x * 1e6, 1)} µm`;
  if (a < 1) return `${fx(x * 1e3, 3)} mm`;
  return `${fx(x, 4)} m`;
}

/** Radians shown as milliradians: 0.0123 -> "12.30". */
export function mrad(v, digits = 2) {
  const x = num(v);
  return x === null ? '—' : fx(x * 1000, digits);
}

/** Radians shown as degrees: 0.0123 -> "0.70". */
export function deg(v, digits = 2) {
  const x = num(v);
  return x === null ? '—' : fx((x * 180) / Math.PI, digits);
}

/** A plain number with fixed digits, "—" when missing. */
export function fixed(v, digits) {
  const x = num(v);
  return x === null ? '—' : fx(x, digits);
}

/** Euclidean norm of a numeric array, or null. */
export function norm(v) {
  if (!Array.isArray(v) || v.length === 0 || !v.every((x) => num(x) !== null)) return null;
  return Math.hypot(...v);
}

/** A target vector in metres as "[0.050, 0.000, 0.700] m". */
export function vecM(v, digits = 3) {
  if (!Array.isArray(v)) return '—';
  return `[${v.map((x) => fixed(x, digits)).join(', ')}] m`;
}
