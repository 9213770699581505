// The robot views and the live plots: top and side views of the robot
// (robotview.js) and the scrolling plots of the last 20 s of simulated time
// (plot.js) with their legends, filled from the state frames and, on each
// (re)connection, from `GET /api/telemetry`.
import { rest } from './link.js';
import { RobotView } from './robotview.js';
import { ScrollPlot } from './plot.js';
import { mm, smallLength, mrad, fixed, norm, num } from './format.js';
import { telemetrySeries } from './telemetry.js';
import { $, setText } from './dom.js';

const PLOT_WINDOW_S = 20;

/** The plots' series colours. */
export const COLORS = { blue: '#1d4ed8', orange: '#c2410c', green: '#15803d', violet: '#7c3aed' };

/** The three cable forces' series, in the live and the preview plots alike. */
export const FORCE_SERIES = [
  { label: 'F1', color: COLORS.blue },
  { label: 'F2', color: COLORS.orange },
  { label: 'F3', color: COLORS.green },
];

/** `v` times `k`, or null when `v` is not a number. */
export const scaled = (v, k) => (num(v) === null ? null : v * k);

/** The force limits of `GET /api/config` as plot limit lines (none for a limit not given). */
export function forceLimits(config) {
  const fmin = num(config.force_min);
  const fmax = num(config.force_max);
  return [
    ...(fmin !== null ? [{ value: fmin, label: `min ${fmin} N` }] : []),
    ...(fmax !== null ? [{ value: fmax, label: `max ${fmax} N` }] : []),
  ];
}

/**
 * Makes the views and the plots. Returns `views` (the two RobotViews, on
 * which other panels draw their layers: the planned path, the payloads, the
 * preview's ghost), `onState(frame)` (each frame: the plots), `render(frame)`
 * (the legends and the views' state, once per animation frame),
 * `setConfig(config)`, `prefill()` (the history from the server) and
 * `draw()`.
 */
export function initLive() {
  const views = [new RobotView($('view-top'), 'xy'), new RobotView($('view-side'), 'xz')];
  $('side-plane').addEventListener('change', (e) => {
    views[1].setPlane(e.target.value);
    $('view-side').setAttribute('aria-label', `Side view (${e.target.value === 'xz' ? 'x–z' : 'y–z'}) of the robot`);
  });

  const C = COLORS;
  const plots = {
    angles: new ScrollPlot($('plot-angles'), { series: [{ label: 'θ', color: C.blue }, { label: 'φ', color: C.orange }], minSpan: 1 }),
    forces: new ScrollPlot($('plot-forces'), {
      series: FORCE_SERIES,
      minSpan: 0.5,
    }),
    error: new ScrollPlot($('plot-error'), { series: [{ label: '|e|', color: C.violet }], minSpan: 0.01, zeroBased: true }),
    errorXyz: new ScrollPlot($('plot-error-xyz'), {
      series: [
        { label: 'x', color: C.blue },
        { label: 'y', color: C.orange },
        { label: 'z', color: C.green },
      ],
      minSpan: 0.01,
    }),
  };

  function onState(s) {
    const p = s.pendulum || {};
    const e = Array.isArray(s.tracking_error) ? s.tracking_error : [];
    const f = Array.isArray(s.cable_forces) ? s.cable_forces : [];
    const en = norm(e);
    plots.angles.push(s.time, [scaled(p.theta, 1e3), scaled(p.phi, 1e3)]);
    plots.forces.push(s.time, [f[0], f[1], f[2]]);
    plots.error.push(s.time, [scaled(en, 1e3)]);
    plots.errorXyz.push(s.time, [0, 1, 2].map((i) => scaled(e[i], 1e3)));
  }

  /** Fills the plots with the last 20 s from `GET /api/telemetry` (silently skipped if unavailable). */
  async function prefill() {
    try {
      const r = await rest('GET', `/api/telemetry?seconds=${PLOT_WINDOW_S}`);
      const s = r.status === 200 ? telemetrySeries(r.body) : null;
      if (!s) return;
      const mul = (a, k) => (a ? a.map((v) => scaled(v, k)) : []);
      const cols = (v, k) => (v ? v.map((c) => mul(c, k)) : [[], [], []]);
      const errNorm = s.error ? s.time.map((_, i) => norm(s.error.map((c) => c[i]))) : [];
      plots.angles.prefill(s.time, [mul(s.theta, 1e3), mul(s.phi, 1e3)]);
      plots.forces.prefill(s.time, cols(s.forces, 1));
      plots.error.prefill(s.time, [mul(errNorm, 1e3)]);
      plots.errorXyz.prefill(s.time, cols(s.error, 1e3));
    } catch {
      /* history is a convenience: live frames fill the plots anyway */
    }
  }

  /** The plots' legends (the latest values) and the views' robot. */
  function render(s) {
    const e = Array.isArray(s.tracking_error) ? s.tracking_error : null;
    for (let i = 0; i < 3; i++) setText(`leg-f${i}`, `${fixed(s.cable_forces?.[i], 2)} N`);
    const p = s.pendulum || {};
    setText('leg-theta', `${mrad(p.theta)} mrad`);
    setText('leg-phi', `${mrad(p.phi)} mrad`);
    setText('leg-err', smallLength(norm(e)));
    ['x', 'y', 'z'].forEach((a, i) => setText(`leg-e${a}`, `${mm(e?.[i])} mm`));
    for (const v of views) v.setState(s);
  }

  /** The pulleys and trackers in the views, the force limits in the legend and the force plot. */
  function setConfig(config) {
    for (const v of views) v.setConfig(config);
    setText('force-min', fixed(num(config.force_min), 1));
    setText('force-max', fixed(num(config.force_max), 1));
    plots.forces.setLimits(forceLimits(config));
  }

  function draw() {
    for (const v of views) v.draw();
    for (const p of Object.values(plots)) p.draw();
  }

  return { views, onState, render, setConfig, prefill, draw };
}
