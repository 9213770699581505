// A preview answer (op `preview`, `POST /api/goals/preview`) as the page
// shows it: its figures, its outcome and where it ran, as text. Shared by
// the preview card (preview.js) and the gains comparison (gainscompare.js).
// DOM-free.
import { mm, smallLength, mrad, fixed, num } from './format.js';

/** Figures of a preview answer, as the card and the gains comparison show them. `better`: lower is better. */
export const PREVIEW_FIGURES = [
  { key: 'outcome', label: 'Outcome', text: (b) => outcomeText(b), compareOnly: true },
  { key: 'duration', label: 'Planned duration', text: (b) => seconds(b.planned_duration) },
  { key: 'track', label: 'Max tracking error', text: (b) => `${mm(b.max_tracking_error_m)} mm`, value: (b) => b.max_tracking_error_m, better: 'lower' },
  { key: 'swing', label: 'Max swing', text: (b) => `${mrad(b.max_swing_rad)} mrad`, value: (b) => b.max_swing_rad, better: 'lower' },
  { key: 'residual', label: 'Residual swing', text: (b) => `${mrad(b.residual_swing_rad, 3)} mrad`, value: (b) => b.residual_swing_rad, better: 'lower' },
  { key: 'settle', label: 'Settling time', text: (b) => (num(b.settling_time_s) === null ? 'does not settle' : seconds(b.settling_time_s)), value: (b) => b.settling_time_s, better: 'lower' },
  { key: 'final', label: 'Final error', text: (b) => smallLength(b.final_error_m) },
  { key: 'forces', label: 'Cable forces', text: (b) => forceEnvelope(b) },
];

const seconds = (v) => (num(v) === null ? '—' : `${fixed(v, 2)} s`);

/** "0.50–8.62 N, 36 saturated ticks" (ticks: control periods at a force limit). */
function forceEnvelope(b) {
  const n = num(b.saturated_ticks);
  const sat = n === null ? '' : n === 0 ? ', never saturated' : `, ${n} saturated tick${n === 1 ? '' : 's'}`;
  return `${fixed(b.min_cable_force_n, 2)}–${fixed(b.max_cable_force_n, 2)} N${sat}`;
}

/** 'infeasible', or the outcome: 'succeeded', 'aborted', 'fault'. */
export function outcomeOf(b) {
  if (!b || b.feasible !== true) return 'infeasible';
  return typeof b.outcome === 'string' ? b.outcome : 'unknown';
}

/** The outcome in words: 'succeeds', 'would be aborted', 'would fault', 'infeasible'. */
export function outcomeText(b) {
  const o = outcomeOf(b);
  return o === 'infeasible' ? 'infeasible' : o === 'succeeded' ? 'succeeds' : o === 'aborted' ? 'would be aborted' : o === 'fault' ? 'would fault' : o;
}

/** Where the run starts, the controller and the load: "from now · el_lqr · 11.5 ms". */
export function previewMeta(b) {
  const parts = [b.from === 'queue_end' ? 'from where the queued goals end' : 'from now'];
  if (typeof b.controller === 'string') parts.push(`controller ${b.controller}`);
  if (num(b.carried_kg)) parts.push(`carrying ${fixed(b.carried_kg, 3)} kg`);
  if (num(b.seed) !== null) parts.push(`noise seed ${b.seed}`);
  if (num(b.compute_ms) !== null) parts.push(`computed in ${fixed(b.compute_ms, 1)} ms`);
  return parts.join(' · ');
}
